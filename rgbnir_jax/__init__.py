"""rgbnir-jax: RGB-NIR stereo in JAX/Flax (Kim and Baek, CVPR 2025), with RAFT-Stereo at its base.

    import rgbnir_jax
    model = rgbnir_jax.load_stereo_model("raftstereo-middlebury.pth")
    disparity = model.disparity(left, right)                         # (N, H, W) pixels

    fusion = rgbnir_jax.load_feature_fusion_model("model_feature_fusion.pth")
    disparity = fusion.disparity(rgb_left, rgb_right, nir_left, nir_right)
    fused = rgbnir_jax.load_image_fusion_model("model_image_fusion.pth").fuse(rgb, nir)
"""

from rgbnir_jax.config import RAFTStereoConfig
from rgbnir_jax.inference import StereoModel, make_disparity_fn
from rgbnir_jax.loading import load_stereo_model

_FUSION_EXPORTS = ("FeatureFusionConfig", "load_feature_fusion_model", "load_image_fusion_model",
                   "make_feature_fusion_fn", "make_image_fusion_fn")

__all__ = ["RAFTStereoConfig", "StereoModel", "load_stereo_model", "make_disparity_fn", *_FUSION_EXPORTS]
__version__ = "0.1.0"


def __getattr__(name: str):
    # The fusion models import this package's modules, so they are resolved lazily.
    if name in _FUSION_EXPORTS:
        from rgbnir_jax import fusion

        return getattr(fusion, name)
    raise AttributeError(f"module 'rgbnir_jax' has no attribute {name!r}")
