"""Residuals kept for a hand-written backward, stored so that a scanned loop stacks them cheaply.

Inside a `lax.scan` JAX stacks every residual of the body into a (T, ...) array, one dynamic-update-slice
per iteration.  XLA's CPU backend has no bfloat16 dynamic-update-slice (it converts the whole stack to
float32 and back at every iteration); integers it updates in place, so bfloat16 residuals are kept as their
uint16 bits.  The bitcasts are free.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def to_bits(x: jax.Array) -> jax.Array:
    """A bfloat16 array as its uint16 bits; any other dtype unchanged."""
    return jax.lax.bitcast_convert_type(x, jnp.uint16) if x.dtype == jnp.bfloat16 else x


def from_bits(x: jax.Array) -> jax.Array:
    """The inverse of `to_bits`: uint16 bits back to bfloat16; any other dtype unchanged."""
    return jax.lax.bitcast_convert_type(x, jnp.bfloat16) if x.dtype == jnp.uint16 else x
