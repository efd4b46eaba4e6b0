"""The paper's RGB-NIR fusions: attentional feature fusion, learned HSV image fusion, classical fusions.

    from rgbnir_jax.fusion import load_image_fusion_model, classical
    fused = load_image_fusion_model("model_image_fusion.pth").fuse(rgb, nir)   # (N, H, W, 3) 0..255
    baseline = classical.hsv_fusion(rgb, nir)

Names are imported lazily (so that `rgbnir_jax.feature_fusion_config` can use `fusion.attention` without an
import cycle).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "load_image_fusion_model": "rgbnir_jax.fusion.loading",
    "load_feature_fusion_model": "rgbnir_jax.fusion.loading",
    "make_image_fusion_fn": "rgbnir_jax.fusion.image_fusion",
    "make_feature_fusion_fn": "rgbnir_jax.fusion.api",
    "FeatureFusionModel": "rgbnir_jax.fusion.api",
    "ImageFusionModel": "rgbnir_jax.fusion.api",
    "FeatureFusionConfig": "rgbnir_jax.feature_fusion_config",
    "make_fusion": "rgbnir_jax.fusion.attention",
    "MSCAM": "rgbnir_jax.fusion.attention",
    "FUSIONS": "rgbnir_jax.fusion.attention",
    "rgb_to_hsv": "rgbnir_jax.fusion.color",
    "hsv_to_rgb": "rgbnir_jax.fusion.color",
    "guided_filter": "rgbnir_jax.fusion.guided_filter",
    "CLASSICAL_FUSIONS": "rgbnir_jax.fusion.classical",
}

__all__ = sorted(_EXPORTS) + ["classical"]


def __getattr__(name: str):
    if name == "classical":
        return importlib.import_module("rgbnir_jax.fusion.classical")
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'rgbnir_jax.fusion' has no attribute {name!r}")
