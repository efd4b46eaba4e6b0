"""SSIM (Wang et al. 2004) in jnp, as a per-pixel map for photometric losses.

The statistics are box means over a `window` x `window` neighbourhood (3 x 3 by default, the usual choice of
self-supervised stereo and depth losses) with reflection padding, so the map keeps the input's size.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["ssim", "box_mean"]


def box_mean(x: jax.Array, window: int) -> jax.Array:
    """Mean over a `window` x `window` box around every pixel; (N, H, W, C) -> (N, H, W, C), reflect-padded."""
    r = window // 2
    padded = jnp.pad(x, ((0, 0), (r, r), (r, r), (0, 0)), mode="reflect")
    summed = jax.lax.reduce_window(padded, 0.0, jax.lax.add, (1, window, window, 1), (1, 1, 1, 1), "VALID")
    return summed / float(window * window)


def ssim(x: jax.Array, y: jax.Array, *, data_range: float = 1.0, window: int = 3, k1: float = 0.01,
         k2: float = 0.03) -> jax.Array:
    """Per-pixel structural similarity of two image batches.

    Args:
      x, y: (N, H, W, C) images on the same scale, 0..`data_range`.
      data_range: the dynamic range (1.0 for 0..1 images, 255.0 for 0..255).
      window: odd box size of the local statistics (H and W must exceed window // 2).
      k1, k2: the stabilising constants, C1 = (k1 L)^2 and C2 = (k2 L)^2.
    Returns:
      (N, H, W, C) float32 SSIM in [-1, 1]; 1 where the images agree.
    """
    if window % 2 != 1 or window < 1:
        raise ValueError(f"window must be a positive odd size, got {window}")
    x = x.astype(jnp.float32)
    y = y.astype(jnp.float32)
    c1 = (k1 * data_range) ** 2
    c2 = (k2 * data_range) ** 2
    mu_x, mu_y = box_mean(x, window), box_mean(y, window)
    var_x = box_mean(x * x, window) - mu_x * mu_x
    var_y = box_mean(y * y, window) - mu_y * mu_y
    cov = box_mean(x * y, window) - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * cov + c2)
    den = (mu_x * mu_x + mu_y * mu_y + c1) * (var_x + var_y + c2)
    return num / den
