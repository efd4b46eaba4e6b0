"""Resampling between the GRU levels and the convex upsampling of the flow, NHWC."""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


def pool2x(x: jax.Array) -> jax.Array:
    """`F.avg_pool2d(x, 3, stride=2, padding=1)`: padding counts in the mean (always divides by 9)."""
    return nn.avg_pool(x, (3, 3), strides=(2, 2), padding=((1, 1), (1, 1)), count_include_pad=True)


@functools.lru_cache(maxsize=64)
def _align_corners_matrix(size_out: int, size_in: int) -> np.ndarray:
    """(size_out, size_in) linear interpolation weights with `align_corners=True`."""
    m = np.zeros((size_out, size_in), np.float32)
    if size_in == 1 or size_out == 1:
        m[:, 0] = 1.0
        return m
    src = np.arange(size_out, dtype=np.float64) * (size_in - 1) / (size_out - 1)
    lo = np.minimum(np.floor(src).astype(np.int64), size_in - 1)
    hi = np.minimum(lo + 1, size_in - 1)
    w = (src - lo).astype(np.float32)
    rows = np.arange(size_out)
    np.add.at(m, (rows, lo), 1.0 - w)
    np.add.at(m, (rows, hi), w)
    return m


def resize_align_corners(x: jax.Array, height: int, width: int) -> jax.Array:
    """`F.interpolate(x, (height, width), mode='bilinear', align_corners=True)` on (N, h, w, C)."""
    mh = jnp.asarray(_align_corners_matrix(height, x.shape[1]), x.dtype)
    mw = jnp.asarray(_align_corners_matrix(width, x.shape[2]), x.dtype)
    x = jnp.einsum("oh,nhwc->nowc", mh, x, precision=jax.lax.Precision.HIGHEST)
    return jnp.einsum("pw,nowc->nopc", mw, x, precision=jax.lax.Precision.HIGHEST)


@functools.partial(jax.checkpoint, static_argnums=(2,))  # backward recomputes the softmax: one residual (the mask)
def convex_upsample(flow: jax.Array, mask: jax.Array, factor: int) -> jax.Array:
    """Convex combination upsampling of a one-channel flow (RAFT's `upsample_flow`).

    Args:
      flow: (N, h, w) x-flow at feature resolution, in feature pixels.
      mask: (N, h, w, 9 * factor**2) logits, channel = k * factor**2 + i * factor + j for neighbour k
        (row-major 3x3) and sub-pixel (i, j), as the reference's `view(N, 1, 9, f, f, h, w)` reads them.
      factor: 2**n_downsample.
    Returns:
      (N, h * factor, w * factor) flow in full-resolution pixels.

    The softmax over the 9 neighbours and the weighted sum are written out over the 9 slices: elementwise
    work XLA fuses forward and backward (a softmax over a middle axis ran as separate reduce kernels in the
    backward).  The max is a stop-gradient shift, which changes no value or gradient.
    """
    n, h, w = flow.shape
    logits = mask.astype(jnp.float32).reshape(n, h, w, 9, factor * factor)
    parts = [logits[..., k, :] for k in range(9)]
    top = jax.lax.stop_gradient(functools.reduce(jnp.maximum, parts))
    exps = [jnp.exp(p - top) for p in parts]
    padded = jnp.pad(factor * flow.astype(jnp.float32), ((0, 0), (1, 1), (1, 1)))
    neighbours = [padded[:, dy:dy + h, dx:dx + w, None] for dy in range(3) for dx in range(3)]
    total = functools.reduce(jnp.add, exps)
    up = functools.reduce(jnp.add, [e * v for e, v in zip(exps, neighbours)]) / total  # (N, h, w, f * f)
    up = up.reshape(n, h, w, factor, factor).transpose(0, 1, 3, 2, 4)
    return up.reshape(n, h * factor, w * factor)
