"""Boundary validation for the fusion entry points: shapes, dtypes and (for concrete arrays) the 0..255 range.

Every public function here calls these before tracing anything, so a bad argument fails with a ValueError that
names it.  Inside `jit` the values are tracers: only shapes and dtypes are checked there.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_dtype_range(x, name: str):
    dtype = np.dtype(x.dtype)
    if dtype == np.bool_ or not (np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating)):
        raise ValueError(f"{name} must be a uint8 or float image with values in 0..255, got dtype {dtype}")
    if _is_concrete(x) and x.size:
        lo, hi = float(np.min(x)), float(np.max(x))
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(f"{name} contains NaN or infinite values")
        if lo < 0 or hi > 255:
            raise ValueError(f"{name} must have values in 0..255, got range [{lo:g}, {hi:g}]")


def check_rgb(x, name: str = "rgb", *, batched: bool = True):
    """(N, H, W, 3) (or (H, W, 3) when `batched=False`) uint8/float 0..255 -> float32 jnp array."""
    if not hasattr(x, "shape"):
        x = np.asarray(x)
    want = 4 if batched else 3
    if x.ndim != want or x.shape[-1] != 3:
        form = "(N, H, W, 3)" if batched else "(H, W, 3)"
        raise ValueError(f"{name} must have shape {form}, got {tuple(x.shape)}")
    _check_dtype_range(x, name)
    return jnp.asarray(x, jnp.float32)


def check_nir(x, name: str = "nir", *, like=None):
    """(N, H, W) or (N, H, W, 1) uint8/float 0..255 -> float32 (N, H, W, 1); `like` an RGB it must match."""
    if not hasattr(x, "shape"):
        x = np.asarray(x)
    if x.ndim == 3:
        x = x[..., None]
    if x.ndim != 4 or x.shape[-1] != 1:
        raise ValueError(f"{name} must have shape (N, H, W) or (N, H, W, 1), got {tuple(x.shape)}")
    if like is not None and tuple(x.shape[:3]) != tuple(like.shape[:3]):
        raise ValueError(f"{name} must match the RGB image's (N, H, W) = {tuple(like.shape[:3])}, "
                         f"got {tuple(x.shape[:3])}")
    _check_dtype_range(x, name)
    return jnp.asarray(x, jnp.float32)


def check_positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def check_unit_interval(value, name: str) -> float:
    if not isinstance(value, (int, float, np.floating, np.integer)) or not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
    return float(value)
