"""Boundary handling shared by the classical fusions: one image or a batch in (`classical` module doc), the same
form out.  `rgb_nir_inputs` / `gray_inputs` validate (ValueError naming the argument, `rgbnir_jax.contract`) and
return batched float32 arrays with a flag saying whether a batch axis was added, which `restore` removes.
"""

from __future__ import annotations

import numpy as np

import jax.numpy as jnp

from rgbnir_jax.contract import as_image_batch, check_not_unit_range, check_same_shape


def _as_array(x):
    return x if hasattr(x, "shape") else np.asarray(x)


def rgb_nir_inputs(rgb, nir):
    """Validate an RGB-NIR pair -> (rgb (N, H, W, 3), nir (N, H, W, 1), single) float32 on 0..255.

    `single` is True when the inputs were one (H, W, 3) / (H, W[, 1]) pair (a batch axis of 1 was added).
    """
    rgb, nir = _as_array(rgb), _as_array(nir)
    single = rgb.ndim == 3
    if single and (nir.ndim not in (2, 3) or (nir.ndim == 3 and nir.shape[-1] != 1)):
        raise ValueError(f"nir must have shape (H, W) or (H, W, 1) with an (H, W, 3) rgb, got {tuple(nir.shape)}")
    if not single and rgb.ndim != 4:
        raise ValueError(f"rgb must have shape (H, W, 3) or (N, H, W, 3), got {tuple(rgb.shape)}")
    rgb = as_image_batch(rgb, "rgb")
    nir = as_image_batch(nir[..., None] if nir.ndim == rgb.ndim - 1 and not single else nir, "nir", channels=1,
                         allow_2d=True)
    check_same_shape(rgb, nir, "rgb", "nir", channels_may_differ=True)
    check_not_unit_range(rgb, "rgb")
    check_not_unit_range(nir, "nir")
    return jnp.asarray(rgb, jnp.float32), jnp.asarray(nir, jnp.float32), single


def gray_inputs(first, second, names: tuple[str, str]):
    """Validate two grey images (H, W) or (N, H, W) -> (first, second, single), each (N, H, W) float32 0..255."""
    first, second = _as_array(first), _as_array(second)
    for x, name in zip((first, second), names):
        if x.ndim not in (2, 3):
            raise ValueError(f"{name} must have shape (H, W) or (N, H, W), got {tuple(x.shape)}")
    if first.ndim != second.ndim:
        raise ValueError(f"{names[1]} must have the shape of {names[0]} {tuple(first.shape)}, "
                         f"got {tuple(second.shape)}")
    single = first.ndim == 2
    a, b = (as_image_batch(x[..., None], name, channels=1) for x, name in zip((first, second), names))
    check_same_shape(a, b, *names)
    for x, name in zip((a, b), names):
        check_not_unit_range(x, name)
    return jnp.asarray(a[..., 0], jnp.float32), jnp.asarray(b[..., 0], jnp.float32), single


def restore(x, single: bool):
    """Drop the batch axis `rgb_nir_inputs` / `gray_inputs` added for a single image."""
    return x[0] if single else x
