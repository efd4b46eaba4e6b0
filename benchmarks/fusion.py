"""Benchmarks of the paper's RGB-NIR models: feature-fusion stereo and HSVNet image fusion.

Reference times (`FEATURE_REFERENCE_S`, `IMAGE_REFERENCE_S`) are the authors' PyTorch release's on the
project's reference machine (docs/performance.md): the feature fusion at 544 x 736 (12 iterations, schedule
fusion, nir: 24 GRU updates) and the image fusion of a stereo pair (batch 2).  Weights are freshly initialised
(timing does not depend on their values).  `quick=True` uses tiny sizes to check that the cases run.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from rgbnir_jax import FeatureFusionConfig, load_feature_fusion_model, load_image_fusion_model
from rgbnir_jax import make_feature_fusion_fn, make_image_fusion_fn
from benchmarks.common import Case

FEATURE_REFERENCE_S = 22.9
IMAGE_REFERENCE_S = 8.7


def _images(n: int, h: int, w: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (n, h, w, 3)).astype(np.float32)
    nir = rng.integers(0, 256, (n, h, w, 1)).astype(np.float32)
    return rgb, nir


def _feature_setup(h: int, w: int, iters: int, dtype: str):
    def setup():
        config = FeatureFusionConfig()
        variables = load_feature_fusion_model(None, config).variables
        rgb_l, nir_l = _images(1, h, w, 0)
        rgb_r, nir_r = _images(1, h, w, 1)
        fn = make_feature_fusion_fn(config, iters, compute_dtype=dtype)
        return fn, (variables, *(jnp.asarray(x) for x in (rgb_l, rgb_r, nir_l, nir_r)))

    return setup


def _image_setup(h: int, w: int, dtype: str):
    def setup():
        variables = load_image_fusion_model(None).variables
        rgb, nir = _images(2, h, w)
        return make_image_fusion_fn(compute_dtype=dtype), (variables, jnp.asarray(rgb), jnp.asarray(nir))

    return setup


def benchmarks(*, quick: bool) -> list[Case]:
    """Feature fusion (fusion, nir; 12 iterations) and image fusion of a pair, float32 and bfloat16."""
    h, w = (64, 96) if quick else (544, 736)
    iters = 2 if quick else 12
    repeats = 1 if quick else 3
    cases = []
    for dtype in ("float32", "bfloat16"):
        cases.append(Case(
            name=f"feature_fusion_{dtype}_{h}x{w}_{iters}it",
            setup=_feature_setup(h, w, iters, dtype), repeats=repeats, units="frames",
            reference_s=None if quick else FEATURE_REFERENCE_S,
            note=f"RGB-NIR stereo, schedule fusion,nir: {2 * iters} GRU updates; reference = authors' PyTorch"))
        cases.append(Case(
            name=f"image_fusion_pair_{dtype}_{h}x{w}",
            setup=_image_setup(h, w, dtype), repeats=repeats, units="images", units_per_call=2.0,
            reference_s=None if quick else IMAGE_REFERENCE_S,
            note="HSVNet on a stereo pair (batch 2); reference = authors' PyTorch"))
    return cases
