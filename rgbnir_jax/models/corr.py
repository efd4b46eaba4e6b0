"""The 1-D correlation pyramid and its lookup (the reference's `CorrBlock1D`), NHWC.

All-pairs correlation along each image row, `corr[n, y, x1, x2] = <f1[n, y, x1], f2[n, y, x2]> / sqrt(C)`,
then `levels - 1` average poolings by 2 of the *right* x axis (odd widths lose their last column, like
`F.avg_pool2d`).  The lookup samples level i at `x / 2**i + d`, d = -r..r, with linear interpolation and
zeros outside the row (`grid_sample(..., align_corners=True)` on a 1-pixel-high image).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def build_corr_pyramid(fmap1: jax.Array, fmap2: jax.Array, num_levels: int) -> tuple[jax.Array, ...]:
    """Correlation volumes, float32.

    Args:
      fmap1, fmap2: (N, H, W, C) left and right features.
      num_levels: pyramid levels.
    Returns:
      `num_levels` arrays (N, H, W, W // 2**i).
    """
    f1 = fmap1.astype(jnp.float32)
    f2 = fmap2.astype(jnp.float32)
    corr = jnp.einsum("nhwc,nhvc->nhwv", f1, f2, precision=jax.lax.Precision.HIGHEST)
    corr = corr / jnp.sqrt(jnp.float32(fmap1.shape[-1]))
    pyramid = [corr]
    for _ in range(num_levels - 1):
        w2 = corr.shape[-1] // 2
        corr = 0.5 * (corr[..., 0:2 * w2:2] + corr[..., 1:2 * w2:2])
        pyramid.append(corr)
    return tuple(pyramid)


def lookup_corr(pyramid: tuple[jax.Array, ...], x: jax.Array, radius: int) -> jax.Array:
    """Sample every level around the current match.

    Args:
      pyramid: from `build_corr_pyramid`.
      x: (N, H, W) matched x coordinate in the right image, in feature pixels (coords1's x).
      radius: taps on each side.
    Returns:
      (N, H, W, levels * (2 * radius + 1)) float32, level-major then tap d = -radius..radius.
    """
    taps = jnp.arange(-radius, radius + 2, dtype=jnp.int32)  # the 2r+2 integer neighbours
    out = []
    for i, corr in enumerate(pyramid):
        xi = x.astype(jnp.float32) / (2 ** i)
        base = jnp.floor(xi)
        frac = (xi - base)[..., None]
        idx = base.astype(jnp.int32)[..., None] + taps
        width = corr.shape[-1]
        inside = (idx >= 0) & (idx < width)
        values = jnp.take_along_axis(corr, jnp.clip(idx, 0, width - 1), axis=-1)
        values = jnp.where(inside, values, 0.0)
        # Every tap shares the fractional part, so tap d interpolates neighbours d and d + 1.
        out.append((1.0 - frac) * values[..., :-1] + frac * values[..., 1:])
    return jnp.concatenate(out, axis=-1)
