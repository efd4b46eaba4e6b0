"""Inference wrappers of the paper's two RGB-NIR models: `FeatureFusionModel` and `ImageFusionModel`.

Both validate their image arguments at the boundary (ValueError naming the argument) before anything is
traced, pad to multiples of 32 by edge replication split evenly, and crop back, like `StereoModel`.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

from rgbnir_jax.feature_fusion_config import FeatureFusionConfig
from rgbnir_jax.fusion.attention import STATS_MODES
from rgbnir_jax.fusion.guided_filter import BORDERS
from rgbnir_jax.fusion.image_fusion import make_image_fusion_fn
from rgbnir_jax.models.feature_fusion import RAFTStereoFusion, feature_fusion_forward
from rgbnir_jax.padding import crop, pad_images
from rgbnir_jax.validation import as_image_batch, check_iters, check_same_shape, parse_compute_dtype

PAD_DIVISOR = 32


def _check_stats(fusion_stats: str) -> str:
    if fusion_stats not in STATS_MODES:
        raise ValueError(f"fusion_stats must be one of {STATS_MODES}, got {fusion_stats!r}")
    return fusion_stats


def make_feature_fusion_fn(config: FeatureFusionConfig, iters: int, *, compute_dtype: Any = "float32",
                           all_predictions: bool = False, fusion_stats: str = "batch") -> Callable:
    """A jitted pure `fn(variables, rgb_left, rgb_right, nir_left, nir_right) -> disparity`.

    RGB (N, H, W, 3) and NIR (N, H, W, 1), uint8 or float in 0..255, any H, W (padded to 32 and cropped back;
    values are not checked inside `jit`, `FeatureFusionModel` does that).  Returns positive disparity in
    pixels (= -flow), float32 (N, H, W), or (iters * len(schedule), N, H, W) with `all_predictions`.
    """
    if not isinstance(config, FeatureFusionConfig):
        raise ValueError(f"config must be a FeatureFusionConfig, got {type(config).__name__}")
    iters = check_iters(iters)
    model = RAFTStereoFusion(config, dtype=parse_compute_dtype(compute_dtype),
                             fusion_stats=_check_stats(fusion_stats))

    @jax.jit
    def disparity_fn(variables, rgb_left, rgb_right, nir_left, nir_right):
        if rgb_left.ndim != 4 or rgb_left.shape != rgb_right.shape or rgb_left.shape[-1] != 3:
            raise ValueError(f"rgb_left and rgb_right must both be (N, H, W, 3), got {rgb_left.shape}, "
                             f"{rgb_right.shape}")
        if nir_left.shape != rgb_left.shape[:3] + (1,) or nir_right.shape != nir_left.shape:
            raise ValueError(f"nir_left and nir_right must both be (N, H, W, 1) matching the RGB images, got "
                             f"{nir_left.shape}, {nir_right.shape}")
        nir = jnp.concatenate([nir_left, nir_right], 0).astype(jnp.float32)
        images = jnp.concatenate([rgb_left, rgb_right], 0).astype(jnp.float32)
        padded, pads = pad_images(jnp.concatenate([images, jnp.repeat(nir, 3, axis=-1)], 0), PAD_DIVISOR)
        rl, rr, nl, nr = jnp.split(padded, 4, axis=0)
        _, flow_up = feature_fusion_forward(model, variables, rl, rr, nl[..., :1], nr[..., :1], iters,
                                            all_predictions=all_predictions)
        return -crop(flow_up, pads)

    return disparity_fn


class FeatureFusionModel:
    """The RGB-NIR feature-fusion stereo network with its variables (`rgbnir_jax.load_feature_fusion_model`).

    Attributes: `config` (FeatureFusionConfig), `variables` ({'params', 'batch_stats'}, float32, released
    names), `compute_dtype` ('float32' | 'bfloat16'), `fusion_stats` ('batch' as the release, or 'sample').
    """

    def __init__(self, config: FeatureFusionConfig, variables: Any, compute_dtype: Any = "float32",
                 fusion_stats: str = "batch"):
        self.config = config
        self.variables = variables
        self.compute_dtype = jnp.dtype(parse_compute_dtype(compute_dtype)).name
        self.fusion_stats = _check_stats(fusion_stats)
        self._fns: dict[tuple[int, bool], Callable] = {}

    def _fn(self, iters: int, all_predictions: bool) -> Callable:
        key = (iters, all_predictions)
        if key not in self._fns:
            self._fns[key] = make_feature_fusion_fn(self.config, iters, compute_dtype=self.compute_dtype,
                                                    all_predictions=all_predictions,
                                                    fusion_stats=self.fusion_stats)
        return self._fns[key]

    def _inputs(self, rgb_left, rgb_right, nir_left, nir_right):
        rl = as_image_batch(rgb_left, "rgb_left")
        rr = as_image_batch(rgb_right, "rgb_right")
        nl = as_image_batch(nir_left, "nir_left", channels=1, allow_2d=True)
        nr = as_image_batch(nir_right, "nir_right", channels=1, allow_2d=True)
        check_same_shape(rl, rr, "rgb_left", "rgb_right")
        check_same_shape(rl, nl, "rgb_left", "nir_left", channels_may_differ=True)
        check_same_shape(nl, nr, "nir_left", "nir_right")
        return rl, rr, nl, nr

    def disparity(self, rgb_left, rgb_right, nir_left, nir_right, iters: int | None = None) -> jax.Array:
        """Disparity of the left view after the last GRU update: float32 (N, H, W), positive, pixels.

        Args:
          rgb_left, rgb_right: (N, H, W, 3) or (H, W, 3), uint8 or float in 0..255, any size.
          nir_left, nir_right: (N, H, W) or (N, H, W, 1) (or unbatched), same N, H, W.
          iters: iterations (default `config.valid_iters`, 12); each runs one update per scheduled volume.
        """
        iters = check_iters(self.config.valid_iters if iters is None else iters)
        return self._fn(iters, False)(self.variables, *self._inputs(rgb_left, rgb_right, nir_left, nir_right))

    def predictions(self, rgb_left, rgb_right, nir_left, nir_right, iters: int | None = None) -> jax.Array:
        """Every GRU update's upsampled disparity: float32 (iters * len(schedule), N, H, W)."""
        iters = check_iters(self.config.valid_iters if iters is None else iters)
        return self._fn(iters, True)(self.variables, *self._inputs(rgb_left, rgb_right, nir_left, nir_right))

    def save(self, path) -> None:
        """Write the variables as an orbax directory (`load_feature_fusion_model(path, config)` reads it)."""
        from rgbnir_jax.checkpoint import save_variables

        save_variables(path, self.variables)

    def __repr__(self) -> str:
        return f"FeatureFusionModel({self.config}, compute_dtype={self.compute_dtype!r})"


class ImageFusionModel:
    """HSVNet with its variables (`rgbnir_jax.load_image_fusion_model`).

    `fusion_stats` as in `FeatureFusionModel` (here a batch is N independent images); `border` the guided
    filter's border handling ('release' | 'normalized'); `release_crop` (default True, for parity) reproduces
    the release's top-left crop of padded results, which shifts the image when H or W is not a multiple of
    32; `release_crop=False` keeps the fused image aligned with its inputs.
    """

    def __init__(self, variables: Any, compute_dtype: Any = "float32", *, fusion_stats: str = "batch",
                 border: str = "release", release_crop: bool = True):
        if border not in BORDERS:
            raise ValueError(f"border must be one of {BORDERS}, got {border!r}")
        self.variables = variables
        self.compute_dtype = jnp.dtype(parse_compute_dtype(compute_dtype)).name
        self.fusion_stats = _check_stats(fusion_stats)
        self.border = border
        self.release_crop = bool(release_crop)
        self._fn = make_image_fusion_fn(compute_dtype=self.compute_dtype, fusion_stats=self.fusion_stats,
                                        border=border, release_crop=self.release_crop)

    def fuse(self, rgb, nir) -> jax.Array:
        """Fused colour image, float32 (N, H, W, 3) in 0..255.

        rgb: (N, H, W, 3) or (H, W, 3); nir: (N, H, W), (N, H, W, 1) or unbatched; uint8 or float 0..255.
        """
        rgb = as_image_batch(rgb, "rgb")
        nir = as_image_batch(nir, "nir", channels=1, allow_2d=True)
        check_same_shape(rgb, nir, "rgb", "nir", channels_may_differ=True)
        return self._fn(self.variables, rgb, nir)

    def save(self, path) -> None:
        from rgbnir_jax.checkpoint import save_variables

        save_variables(path, self.variables)

    def __repr__(self) -> str:
        return f"ImageFusionModel(compute_dtype={self.compute_dtype!r}, border={self.border!r})"
