"""The paper's learned HSV image fusion as one pure function of HSVNet's variables and the images.

Kim and Baek, CVPR 2025, Sec. 4.1 (the release's `net/image_fusion.py`): HSVNet
(`rgbnir_jax.models.hsvnet`) gives two weights per pixel; the HSV brightness becomes `w0 V + w1 NIR`, the
image goes back to RGB, and the NIR-guided filter (radius 5, eps 1e-6 on 0..1, the release's values)
removes the blend's halos.
"""

from __future__ import annotations

import jax.numpy as jnp

from rgbnir_jax.contract import PAD_DIVISOR
from rgbnir_jax.fusion.color import hsv_to_rgb, rgb_to_hsv
from rgbnir_jax.fusion.guided_filter import guided_filter
from rgbnir_jax.models.hsvnet import HSVNet
from rgbnir_jax.models.padding import pad_images

GUIDED_RADIUS = 5
GUIDED_EPS = 1e-6


def hsv_blend(rgb, nir, weights):
    """`V' = w0 V + w1 NIR` in HSV (V on 0..255), back to RGB: (N,H,W,3), (N,H,W,1), (N,H,W,2) -> (N,H,W,3)."""
    hsv = rgb_to_hsv(rgb)
    v = weights[..., :1] * hsv[..., 2:3] + weights[..., 1:2] * nir
    return hsv_to_rgb(jnp.concatenate([hsv[..., :2], v], axis=-1))


def image_fusion_forward(model: HSVNet, variables, rgb, nir, *, border: str = "release",
                         release_crop: bool = True):
    """The whole fusion as one program (pad, weights, HSV blend, NIR-guided filter, crop): rgb (N, H, W, 3) and
    nir (N, H, W, 1), float32 0..255, any size, to (N, H, W, 3) float32 on 0..255.  `border`: the guided
    filter's ("release" for parity, or "normalized"); `release_crop`: the release's top-left H x W crop of the
    padded result (parity; it shifts the image by the top/left padding when H or W is not a multiple of 32),
    else the centred crop that keeps the result aligned with the inputs."""
    n, h, w = rgb.shape[:3]
    padded, pads = pad_images(jnp.concatenate([rgb, jnp.repeat(nir, 3, axis=-1)], 0), PAD_DIVISOR)
    prgb, pnir = padded[:n], padded[n:, ..., :1]
    weights = model.apply(variables, prgb, pnir, method=HSVNet.weights)
    blended = hsv_blend(prgb, pnir, weights)
    out = guided_filter(pnir / 255.0, blended / 255.0, GUIDED_RADIUS, GUIDED_EPS, border=border) * 255.0
    top, left = (0, 0) if release_crop else (pads[0][0], pads[1][0])
    return jnp.clip(out[:, top:top + h, left:left + w], 0.0, 255.0)
