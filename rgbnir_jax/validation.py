"""Checks at the public boundary: every image argument is validated before anything is traced."""

from __future__ import annotations

from typing import Any

import numpy as np


def as_image_batch(value: Any, name: str, *, channels: int | tuple[int, ...] = 3,
                   allow_2d: bool = False) -> np.ndarray | Any:
    """Validate an image (H, W, C) or batch (N, H, W, C) in 0..255 and return it batched.

    Args:
      value: uint8 or float array (numpy or jax) with values in 0..255.
      name: the argument's name, for error messages.
      channels: the accepted channel counts.
      allow_2d: also accept (N, H, W) / (H, W) single-channel images (a channel axis is added).
    Raises:
      ValueError: naming `name` and what was wrong (type, rank, channels, empty, non-finite, range).
    """
    accepted = (channels,) if isinstance(channels, int) else tuple(channels)
    if not hasattr(value, "shape") or not hasattr(value, "dtype"):
        try:
            value = np.asarray(value)
        except Exception as err:  # noqa: BLE001
            raise ValueError(f"{name} must be an array, got {type(value).__name__}") from err
    dtype = np.dtype(value.dtype)
    if not (dtype == np.uint8 or np.issubdtype(dtype, np.floating) or np.issubdtype(dtype, np.integer)):
        raise ValueError(f"{name} must hold uint8 or float values in 0..255, got dtype {dtype}")
    if allow_2d and value.ndim in (2, 3) and (value.ndim == 2 or value.shape[-1] not in accepted):
        value = value[..., None]
    if value.ndim == 3:
        value = value[None]
    if value.ndim != 4:
        expected = "(H, W, C) or (N, H, W, C)" + (", (H, W) or (N, H, W)" if allow_2d else "")
        raise ValueError(f"{name} must have shape {expected}, got shape {tuple(value.shape)}")
    if value.shape[-1] not in accepted:
        raise ValueError(f"{name} must have {' or '.join(map(str, accepted))} channels in the last axis (NHWC), "
                         f"got shape {tuple(value.shape)}")
    if 0 in value.shape:
        raise ValueError(f"{name} is empty: shape {tuple(value.shape)}")
    if dtype != np.uint8:
        host = np.asarray(value)
        if not np.all(np.isfinite(host)):
            raise ValueError(f"{name} contains non-finite values (NaN or inf)")
        low, high = float(host.min()), float(host.max())
        if low < 0 or high > 255:
            raise ValueError(f"{name} must lie in 0..255, got values in [{low:g}, {high:g}]")
    return value


def check_same_shape(a, b, name_a: str, name_b: str, *, channels_may_differ: bool = False) -> None:
    """Both batches describe the same images: equal N, H, W (and C unless `channels_may_differ`)."""
    sa, sb = tuple(a.shape), tuple(b.shape)
    if (sa[:3] != sb[:3]) if channels_may_differ else (sa != sb):
        raise ValueError(f"{name_a} and {name_b} must have the same shape, got {sa} and {sb}")


def check_iters(iters: Any) -> int:
    if isinstance(iters, bool) or not isinstance(iters, (int, np.integer)) or iters < 1:
        raise ValueError(f"iters must be an integer >= 1, got {iters!r}")
    return int(iters)


def parse_compute_dtype(compute_dtype: Any):
    """'float32' | 'bfloat16' (or the jnp dtypes) -> the jnp dtype."""
    import jax.numpy as jnp

    table = {"float32": jnp.float32, "bfloat16": jnp.bfloat16}
    key = compute_dtype if isinstance(compute_dtype, str) else np.dtype(compute_dtype).name
    if key not in table:
        raise ValueError(f"compute_dtype must be 'float32' or 'bfloat16', got {compute_dtype!r}")
    return table[key]
