"""Classical RGB-NIR image fusions the CVPR 2025 paper compares against, as pure, batched, jit-able jnp functions.

Each takes `rgb` (H, W, 3) with `nir` (H, W) or (H, W, 1), or a batch `rgb` (N, H, W, 3) with `nir` (N, H, W) or
(N, H, W, 1), uint8 or float on 0..255, and returns the fused image in rgb's shape, float32 on 0..255 (saturated).
Arguments are validated before tracing (ValueError naming the argument); tuning parameters are static,
keyword-only Python values.  This module is the one to import from:
- `adaptive_fusion` (`adaptive.py`: Awad et al. 2019) and `bayesian_fusion`, `bayesian_fusion_gray`
  (`bayesian.py`: Zhao et al. 2020, per R, G, B channel with NIR as the infrared image), each as its authors'
  MATLAB code computes it;
- `ycbcr_fusion`: Herrera-Arellano, Peregrina-Barreto and Terol-Villalobos, "Color outdoor image enhancement by
  V-NIR fusion and weighted luminance", IEEE ROPEC 2019, as the paper's supplement writes it (no public code);
- `hsv_fusion`: Fredembach and Suesstrunk, "Colouring the near-infrared", IS&T CIC 2008 (NIR blended into V);
- `channel_sum`: the saturating per-channel sum `min(RGB + NIR, 255)`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from rgbnir_jax.contract import check_unit_interval
from rgbnir_jax.fusion._classical_io import restore, rgb_nir_inputs
from rgbnir_jax.fusion.adaptive import adaptive_fusion
from rgbnir_jax.fusion.bayesian import bayesian_fusion, bayesian_fusion_gray
from rgbnir_jax.fusion.color import hsv_to_rgb, rgb_to_hsv

__all__ = ["adaptive_fusion", "bayesian_fusion", "bayesian_fusion_gray", "ycbcr_fusion", "hsv_fusion",
           "channel_sum", "rgb_to_ycbcr", "ycbcr_to_rgb", "CLASSICAL_FUSIONS"]

# Full-range ("JPEG") BT.601 YCbCr, ITU-T T.871 (JFIF) section 7: Y = 0.299 R + 0.587 G + 0.114 B on the RGB scale,
# Cb, Cr centred on 0 (T.871 adds 128 for storage; the centred values are what gets scaled here).
_RGB_TO_YCC = np.array([[0.299, 0.587, 0.114],
                        [-0.168736, -0.331264, 0.5],
                        [0.5, -0.418688, -0.081312]])
_YCC_TO_RGB = np.linalg.inv(_RGB_TO_YCC)


def rgb_to_ycbcr(rgb):
    """(..., 3) RGB -> (..., 3) full-range BT.601 YCbCr on the same scale, Cb and Cr centred on 0 (T.871)."""
    return jnp.einsum("...c,dc->...d", rgb, jnp.asarray(_RGB_TO_YCC, jnp.float32))


def ycbcr_to_rgb(ycc):
    """Inverse of `rgb_to_ycbcr`."""
    return jnp.einsum("...c,dc->...d", ycc, jnp.asarray(_YCC_TO_RGB, jnp.float32))


def _out(x, single):
    return restore(jnp.clip(x, 0.0, 255.0).astype(jnp.float32), single)


def ycbcr_fusion(rgb, nir, *, i_max: float = 255.0):
    """Weighted-luminance fusion (Herrera-Arellano et al. 2019) as the CVPR 2025 paper's supplement writes it.

    On 0..255 values: `l_V = (NIR - Y) / I_max`, `Y' = Y l_V + NIR (1 - l_V)`, `m = (Y - Y') / Y` (0 where Y = 0),
    `Cb' = (1 + m) Cb`, `Cr' = (1 + m) Cr`, back to RGB, saturated to 0..255.  Choices the supplement leaves open:

    - YCbCr: full-range BT.601 (ITU-T T.871 / JFIF), so `Y = 0.299 R + 0.587 G + 0.114 B` lies on the same 0..255
      scale as NIR (so l_V = 0 where NIR equals the luminance) and is 0 on black pixels, the case the
      supplement's "m = 0 where Y = 0" provides for (studio-swing Y never reaches 0).
    - I_max = 255, the largest 8-bit intensity (keyword `i_max`), so l_V lies in [-1, 1].
    - Chroma scaled about its neutral point: Cb and Cr centred on 0 are multiplied by 1 + m (scaling the offset
      storage values, 128 + Cb, would shift the hue of every pixel).
    - m from the unclipped Y'; only the final RGB is saturated.
    With `nir` equal to Y the output is `rgb` (l_V = 0, Y' = Y, m = 0).

    rgb, nir: as the module doc; returns the fused image in rgb's shape, float32 on 0..255.
    """
    if not (isinstance(i_max, (int, float)) and i_max > 0):
        raise ValueError(f"i_max must be a positive number, got {i_max!r}")
    rgb, nir, single = rgb_nir_inputs(rgb, nir)
    ycc = rgb_to_ycbcr(rgb)
    y = ycc[..., :1]
    weight = (nir - y) / i_max
    y_new = y * weight + nir * (1.0 - weight)
    positive = y > 0
    m = jnp.where(positive, (y - y_new) / jnp.where(positive, y, 1.0), 0.0)
    return _out(ycbcr_to_rgb(jnp.concatenate([y_new, (1.0 + m) * ycc[..., 1:]], axis=-1)), single)


def hsv_fusion(rgb, nir, *, weight: float = 0.5):
    """HSV V-blend (Fredembach 2008): `V' = (1 - weight) V + weight NIR`, H and S kept, back to RGB: the fused
    image in rgb's shape, float32 on 0..255 (`rgb` itself where `nir == V`); weight: the NIR share in [0, 1]."""
    weight = check_unit_interval(weight, "weight")
    rgb, nir, single = rgb_nir_inputs(rgb, nir)
    hsv = rgb_to_hsv(rgb / 255.0)
    v = (1.0 - weight) * hsv[..., 2:3] + weight * (nir / 255.0)
    return _out(hsv_to_rgb(jnp.concatenate([hsv[..., :2], v], axis=-1)) * 255.0, single)


def channel_sum(rgb, nir):
    """Simple channel sum: `out_c = min(RGB_c + NIR, 255)` for c in R, G, B (saturating addition, on 0..255)."""
    rgb, nir, single = rgb_nir_inputs(rgb, nir)
    return _out(rgb + nir, single)


CLASSICAL_FUSIONS = {
    "hsv": hsv_fusion,
    "ycbcr": ycbcr_fusion,
    "adaptive": adaptive_fusion,
    "channel_sum": channel_sum,
    "bayesian": bayesian_fusion,
}
