"""Adaptive NIR-visible fusion of Awad, Elliethy and Aly, as their MATLAB code computes it.

M. Awad, A. Elliethy and H. A. Aly, "Adaptive near-infrared and visible fusion for fast image enhancement",
IEEE Trans. Computational Imaging 6, 2019; code `ahmed-elliethy/rgb_ni_fusion`, files `ColorPreserveFusion.m`
(CPF below) and `LCP.m`.  Re-derived in jnp from reading that code (no code copied).  Steps, on 0..1 images
(`im2double`, CPF line 53-54):

1. Visible luminance `Y`: MATLAB's `rgb2ycbcr` on doubles (CPF 56), studio-swing ITU-R BT.601,
   `Y = (16 + 65.481 R + 128.553 G + 24.966 B) / 255` with R, G, B on 0..1 (so Y lies in 16/255..235/255).
2. Local contrast of `Y` and of `NIR` (LCP; window N = 5, CPF 55): `LC = alpha range5(I) + (1 - alpha) maxgrad5(I)`
   with alpha = 0.5 (CPF 60-62).  `range5` is max - min over the 5 x 5 window of the image zero-padded by 2
   (LCP 38, 41; `nlfilter` over the padded image, cropped back, LCP 43-45), so at the border the zeros count.
   `maxgrad5` is the 5 x 5 maximum of the gradient magnitude `sqrt(gx^2 + gy^2)`, `gx = (I(x+1) - I(x-1)) / 2`
   (`imgradient(.., 'CentralDifference')`, LCP 39-40), of the same zero-padded image: the gradient sees the zeros
   outside, and a window at the border reaches two pixels into the padding.  (LCP's third output `LC`, the
   ratio, is not used by CPF.)
3. Fusion map `M = max(0, (LC_nir - LC_vis) / LC_nir)` (CPF 63), 0 where LC_nir = 0 (MATLAB's max(0, NaN) and
   max(0, -Inf) are 0).
4. NIR high pass `D = NIR - G * NIR`, G the 19 x 19 Gaussian (`fspecial`, HSIZE 19, CPF 69-70) of sigma
   `sqrt(log(sqrt 2)) / pi / 0.05` = 3.7478 px (CPF 65-67), convolved with replicated borders (CPF 73-74).
5. `F_c = rgb_c + 1.5 M D` on each of R, G, B (CPF 77-80), saturated to 0..1 (`im2uint8`, CPF 81; this module
   clips on 0..255 and leaves the rounding to the caller).

`add_to="luminance"` is the variant the CVPR 2025 paper's supplement describes (the detail added to the YCbCr
luminance and converted back).  The supplement names no matrix; the same studio-swing BT.601 YCbCr as step 1 is
used (MATLAB's `ycbcr2rgb` inverse).  Its inverse maps a luminance change dY to dR = dG = dB = 255/219 dY, so
this variant is the code's result with the gain scaled by 255/219 before saturation.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from jax import lax

from rgbnir_jax.contract import check_choice, check_positive_int, check_unit_interval
from rgbnir_jax.fusion._classical_io import restore, rgb_nir_inputs

WINDOW = 5  # CPF line 55: N = 5, the local-contrast window
ALPHA = 0.5  # CPF line 60
GAIN = 1.5  # CPF line 79
KERNEL_SIZE = 19  # CPF line 69: HSIZE = 19
SIGMA = math.sqrt(math.log(math.sqrt(2.0))) / math.pi / 0.05  # CPF lines 65-67: C_cut / Omega_c, about 3.7478
ADD_TO = ("rgb", "luminance")

# MATLAB rgb2ycbcr (studio-swing BT.601): rows Y, Cb, Cr; coefficients per 0..1 input, offsets on the 0..255 scale.
_YCC_T = np.array([[65.481, 128.553, 24.966],
                   [-37.797, -74.203, 112.0],
                   [112.0, -93.786, -18.214]])
_YCC_OFFSET = np.array([16.0, 128.0, 128.0])


def rgb_to_ycbcr_studio(rgb01):
    """(..., 3) RGB on 0..1 -> (..., 3) YCbCr on 0..1 as MATLAB's `rgb2ycbcr` on doubles (Y in 16/255..235/255)."""
    return jnp.einsum("...c,dc->...d", rgb01, jnp.asarray(_YCC_T / 255.0, jnp.float32)) + (_YCC_OFFSET / 255.0)


def ycbcr_studio_to_rgb(ycc01):
    """Inverse of `rgb_to_ycbcr_studio` (MATLAB's `ycbcr2rgb` on doubles): (..., 3) -> (..., 3) on 0..1."""
    inv = np.linalg.inv(_YCC_T / 255.0)
    return jnp.einsum("...c,dc->...d", ycc01 - (_YCC_OFFSET / 255.0), jnp.asarray(inv, jnp.float32))


def _window(x, op, init, size: int):
    """`op`-reduce over size x size windows of (N, H, W) x, 'valid': (N, H + size - 1, ...) -> (N, H, W)."""
    return lax.reduce_window(x, init, op, (1, size, size), (1, 1, 1), "VALID")


def local_contrast(img, *, window: int = WINDOW, alpha: float = ALPHA):
    """LCP.m's contrast of (N, H, W) images on 0..1: `alpha range + (1 - alpha) max gradient`, (N, H, W).

    Both terms over window x window neighbourhoods of the image zero-padded by window // 2 (see module doc).
    """
    r = window // 2
    padded = jnp.pad(img, ((0, 0), (r, r), (r, r)))
    spread = _window(padded, lax.max, -jnp.inf, window) - _window(padded, lax.min, jnp.inf, window)
    # the gradient on a ring one pixel wider, so that its central differences also see the zeros outside
    z = jnp.pad(img, ((0, 0), (r + 1, r + 1), (r + 1, r + 1)))
    gy = (z[:, 2:, 1:-1] - z[:, :-2, 1:-1]) * 0.5
    gx = (z[:, 1:-1, 2:] - z[:, 1:-1, :-2]) * 0.5
    max_grad = _window(jnp.sqrt(gx * gx + gy * gy), lax.max, -jnp.inf, window)
    return alpha * spread + (1.0 - alpha) * max_grad


def fusion_map(lc_nir, lc_vis):
    """CPF line 63: `max(0, (LC_nir - LC_vis) / LC_nir)`, 0 where LC_nir is 0 (as MATLAB's max with NaN, -Inf)."""
    positive = lc_nir > 0
    ratio = (lc_nir - lc_vis) / jnp.where(positive, lc_nir, 1.0)
    return jnp.where(positive, jnp.maximum(ratio, 0.0), 0.0)


def gaussian_kernel1d(size: int, sigma: float) -> np.ndarray:
    """1-D factor of MATLAB's `fspecial('gaussian', size, sigma)` (its 2-D kernel is the outer product), sum 1.

    fspecial also zeroes entries below eps * max; none are that small for the code's size 19 and sigma 3.75.
    """
    x = np.arange(size, dtype=np.float64) - (size - 1) / 2
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return (k / k.sum()).astype(np.float32)


def gaussian_low_pass(img, *, size: int = KERNEL_SIZE, sigma: float = SIGMA):
    """`imfilter(img, fspecial('gaussian', size, sigma), 'conv', 'replicate')` of (N, H, W) images, separably."""
    k = gaussian_kernel1d(size, sigma)
    r = size // 2
    h, w = img.shape[1:]
    x = jnp.pad(img, ((0, 0), (r, r), (r, r)), mode="edge")
    rows = sum(float(k[i]) * x[:, i:i + h, :] for i in range(size))
    return sum(float(k[i]) * rows[:, :, i:i + w] for i in range(size))


def adaptive_fusion(rgb, nir, *, add_to: str = "rgb", gain: float = GAIN, alpha: float = ALPHA,
                    window: int = WINDOW, kernel_size: int = KERNEL_SIZE, sigma: float = SIGMA):
    """Awad et al. 2019 as `ColorPreserveFusion.m` computes it (module doc): rgb + gain M highpass(nir), the
    fused image in rgb's shape ((H, W, 3) or (N, H, W, 3); nir (H, W[, 1]) or (N, H, W[, 1]); 0..255), float32
    on 0..255, saturated (round it for the code's uint8 output).  `add_to`: "rgb" (the authors' code) or
    "luminance" (the supplement's variant); gain, alpha, window, kernel_size, sigma: the code's constants."""
    add_to, alpha = check_choice(add_to, "add_to", ADD_TO), check_unit_interval(alpha, "alpha")
    window, kernel_size = check_positive_int(window, "window"), check_positive_int(kernel_size, "kernel_size")
    if window % 2 == 0 or kernel_size % 2 == 0:
        raise ValueError(f"window and kernel_size must be odd, got {window} and {kernel_size}")
    if not (isinstance(sigma, (int, float)) and sigma > 0):
        raise ValueError(f"sigma must be a positive number, got {sigma!r}")
    if not isinstance(gain, (int, float)):
        raise ValueError(f"gain must be a number, got {gain!r}")
    rgb, nir, single = rgb_nir_inputs(rgb, nir)
    rgb01, nir01 = rgb / 255.0, nir[..., 0] / 255.0
    ycc = rgb_to_ycbcr_studio(rgb01)
    lc_nir = local_contrast(nir01, window=window, alpha=alpha)
    lc_vis = local_contrast(ycc[..., 0], window=window, alpha=alpha)
    detail = (gain * fusion_map(lc_nir, lc_vis) * (nir01 - gaussian_low_pass(nir01, size=kernel_size,
                                                                              sigma=sigma)))[..., None]
    if add_to == "rgb":
        fused = rgb01 + detail
    else:
        fused = ycbcr_studio_to_rgb(jnp.concatenate([ycc[..., :1] + detail, ycc[..., 1:]], axis=-1))
    return restore(jnp.clip(fused * 255.0, 0.0, 255.0).astype(jnp.float32), single)
