"""The CPU kernels' bias addition and instance norm: the plain results, gradients written by hand.

`add_bias(y, bias)` is `y + bias` in y's dtype; its bias gradient sums the cotangent in float32 (JAX's own
transpose sums a bfloat16 cotangent in bfloat16, which XLA's CPU backend rounds at every partial sum and
runs as a slow tree of windows).  `instance_norm(x, eps)` is `nn.InstanceNorm2d` without affine parameters;
its gradient keeps x in its own dtype (as bits, `ops.residual_bits`) and the per-channel statistics and
recomputes x_hat, where autodiff keeps `x - mean` in float32.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from rgbnir_jax.ops.residual_bits import from_bits, to_bits
from rgbnir_jax.ops.xla import instance_stats


@jax.custom_vjp
def add_bias(y: jax.Array, bias: jax.Array) -> jax.Array:
    """`y + bias` over the last axis, in y.dtype; the bias gradient is summed in float32."""
    return y + bias.astype(y.dtype)


def _add_bias_fwd(y, bias):
    return add_bias(y, bias), jnp.zeros((0,), bias.dtype)  # the bias's dtype, no data


def _add_bias_bwd(bias_dtype, g):
    return g, jnp.sum(g, axis=tuple(range(g.ndim - 1)), dtype=jnp.float32).astype(bias_dtype.dtype)


add_bias.defvjp(_add_bias_fwd, _add_bias_bwd)


@functools.partial(jax.custom_vjp, nondiff_argnums=(1,))
def instance_norm(x: jax.Array, eps: float = 1e-5) -> jax.Array:
    """(N, H, W, C) normalised per sample and channel over H, W (biased variance), in x's dtype.

    Gradient: dx = r (g - mean(g) - x_hat mean(g x_hat)), r = 1 / sqrt(var + eps), x_hat recomputed.
    """
    xf, mean, r = instance_stats(x, eps)
    return ((xf - mean) * r).astype(x.dtype)


def _instance_norm_fwd(x, eps):
    xf, mean, r = instance_stats(x, eps)
    return ((xf - mean) * r).astype(x.dtype), (to_bits(x), mean, r)


def _instance_norm_bwd(eps, residuals, g):
    x, mean, r = residuals
    x = from_bits(x)
    # the barrier keeps XLA from sharing the forward's float32 copy of x with this one (and keeping it alive)
    x_hat = (jax.lax.optimization_barrier(x).astype(mean.dtype) - mean) * r
    gf = g.astype(mean.dtype)
    g_mean = jnp.mean(gf, axis=(1, 2), keepdims=True)
    gx_mean = jnp.mean(gf * x_hat, axis=(1, 2), keepdims=True)
    return ((r * (gf - g_mean - x_hat * gx_mean)).astype(x.dtype),)


instance_norm.defvjp(_instance_norm_fwd, _instance_norm_bwd)
