"""The reference kernels: plain `lax` / `jnp` operations, differentiated by JAX's own autodiff.

Every other kernel set computes what these compute (tests/test_ops_kernels.py); accelerators always get
these, and XLA picks its own (cuDNN, ...) implementations for them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_DN = ("NHWC", "HWIO", "NHWC")


def conv(x: jax.Array, kernel: jax.Array, stride: int, padding: int) -> jax.Array:
    """(N, H, W, Cin) x (k, k, Cin, Cout) HWIO -> (N, ho, wo, Cout), symmetric zero padding, in x's dtype."""
    return jax.lax.conv_general_dilated(x, kernel, (stride, stride), ((padding, padding), (padding, padding)),
                                        dimension_numbers=_DN)


def add_bias(y: jax.Array, bias: jax.Array) -> jax.Array:
    """`y + bias` over the last axis, in y's dtype.  Added in the bias's precision (float32), so that its
    gradient sums the cotangent in float32 (a bfloat16 sum of many cancelling terms loses their difference)."""
    return (y.astype(jnp.promote_types(y.dtype, bias.dtype)) + bias).astype(y.dtype)


def instance_stats(x: jax.Array, eps: float):
    """x widened to (at least) float32, its per-sample, per-channel mean and 1 / sqrt(var + eps) over H, W."""
    xf = x.astype(jnp.promote_types(x.dtype, jnp.float32))
    mean = jnp.mean(xf, axis=(1, 2), keepdims=True)
    var = jnp.mean(jnp.square(xf - mean), axis=(1, 2), keepdims=True)
    return xf, mean, jax.lax.rsqrt(var + eps)


def instance_norm(x: jax.Array, eps: float = 1e-5) -> jax.Array:
    """`nn.InstanceNorm2d` without affine parameters on (N, H, W, C): statistics in float32, result in x's dtype."""
    xf, mean, r = instance_stats(x, eps)
    return ((xf - mean) * r).astype(x.dtype)


def sigmoid_gates(zr, cz, cr, c: int):
    """z = sigmoid(zr[..., :c] + cz), r = sigmoid(zr[..., c:] + cr), in float32."""
    f32 = jnp.float32
    return (jax.nn.sigmoid(zr[..., :c].astype(f32) + cz.astype(f32)),
            jax.nn.sigmoid(zr[..., c:].astype(f32) + cr.astype(f32)))


def gru_gates(zr, cz, cr, h, keep_dtype=None):
    """The ConvGRU's update and reset gates: (z, r * h), float32 (`keep_dtype` is for kernels that store
    residuals; unused here)."""
    z, r = sigmoid_gates(zr, cz, cr, h.shape[-1])
    return z, r * h.astype(jnp.float32)


def gru_blend(q_pre, cq, h, z, keep_dtype=None):
    """The ConvGRU's new state h' = (1 - z) h + z tanh(q_pre + cq), float32."""
    q = jnp.tanh(q_pre.astype(jnp.float32) + cq.astype(jnp.float32))
    return (1 - z) * h.astype(jnp.float32) + z * q
