"""rgbnir-jax: RGB-NIR stereo in JAX/Flax (Kim and Baek, CVPR 2025), with RAFT-Stereo at its base.

    import rgbnir_jax
    model = rgbnir_jax.load_stereo_model("raftstereo-middlebury.pth")
    disparity = model.disparity(left, right)        # (N, H, W) pixels
"""

from rgbnir_jax.config import RAFTStereoConfig
from rgbnir_jax.inference import StereoModel, make_disparity_fn
from rgbnir_jax.loading import load_stereo_model

__all__ = ["RAFTStereoConfig", "StereoModel", "load_stereo_model", "make_disparity_fn"]
__version__ = "0.1.0"
