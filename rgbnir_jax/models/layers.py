"""Convolutions and normalisations with PyTorch's semantics, NHWC.

Module names inside the models follow the reference's module paths, so that the '.'-joined flax path of a
parameter is the PyTorch key of the same tensor (`fnet.layer1.0.conv1` -> `kernel` <-> `weight`).
"""

from __future__ import annotations

import functools
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgbnir_jax.models import conv_vjp
from rgbnir_jax.models.init import declared
from rgbnir_jax.models.residual_bits import from_bits, to_bits

Dtype = Any


def conv_nhwc(x: jax.Array, kernel: jax.Array, bias: jax.Array | None, *, stride: int = 1,
              padding: int = 0) -> jax.Array:
    """2-D convolution of (N, H, W, C) by an HWIO kernel with symmetric zero padding, in `x.dtype`.

    `rgbnir_jax.models.conv_vjp.conv2d`: the fastest kernel for the dtype and shape (XLA's convolution in
    float32; Winograd or per-tap matrix products for wide bfloat16 ones), with hand-written gradients that
    run as forward convolutions.
    """
    y = conv_vjp.conv2d(x, kernel.astype(x.dtype), stride, padding)
    return y if bias is None else add_bias(y, bias)


@jax.custom_vjp
def add_bias(y: jax.Array, bias: jax.Array) -> jax.Array:
    """`y + bias` over the last axis, in y.dtype; the bias gradient is summed in float32.

    JAX's own transpose sums a bfloat16 cotangent in bfloat16: XLA's CPU backend rounds every partial sum
    and runs the reduction as a slow tree of windows (bias gradients of 2 x 160 x 352 x 64 off by 4 % of
    their size, 17 ms each; 10 of them in a RAFT-Stereo fine-tuning step).
    """
    return y + bias.astype(y.dtype)


def _add_bias_fwd(y, bias):
    return add_bias(y, bias), jnp.zeros((0,), bias.dtype)  # the bias's dtype, no data


def _add_bias_bwd(bias_dtype, g):
    return g, jnp.sum(g, axis=tuple(range(g.ndim - 1)), dtype=jnp.float32).astype(bias_dtype.dtype)


add_bias.defvjp(_add_bias_fwd, _add_bias_bwd)


class Conv2d(nn.Module):
    """`nn.Conv2d(in, features, kernel_size, stride, padding)` on NHWC: parameters `kernel` (HWIO), `bias`.

    `init` is the weight initialisation of the reference layer ("torch" default or "kaiming_fan_out",
    `rgbnir_jax.models.init`); the bias always gets PyTorch's default.
    """

    features: int
    kernel_size: int
    stride: int = 1
    padding: int | None = None
    use_bias: bool = True
    dtype: Dtype = jnp.float32
    init: str = "torch"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        k = self.kernel_size
        fan_in, fan_out = k * k * x.shape[-1], k * k * self.features
        kernel = self.param("kernel", declared(self.init, fan_in=fan_in, fan_out=fan_out),
                            (k, k, x.shape[-1], self.features))
        bias = self.param("bias", declared("torch", fan_in=fan_in), (self.features,)) if self.use_bias else None
        pad = k // 2 if self.padding is None else self.padding
        return conv_nhwc(x.astype(self.dtype), kernel, bias, stride=self.stride, padding=pad)


def conv2d(features: int, kernel_size: int, *, stride: int = 1, padding: int | None = None,
           dtype: Dtype = jnp.float32, init: str = "torch", name: str | None = None) -> Conv2d:
    """`nn.Conv2d(in, features, kernel_size, stride, padding)`: symmetric zero padding (default k // 2)."""
    return Conv2d(features, kernel_size, stride, padding, dtype=dtype, init=init, name=name)


def _instance_stats(x: jax.Array, eps: float):
    xf = x.astype(jnp.promote_types(x.dtype, jnp.float32))
    mean = jnp.mean(xf, axis=(1, 2), keepdims=True)
    var = jnp.mean(jnp.square(xf - mean), axis=(1, 2), keepdims=True)
    return xf, mean, jax.lax.rsqrt(var + eps)


@functools.partial(jax.custom_vjp, nondiff_argnums=(1,))
def instance_norm(x: jax.Array, eps: float = 1e-5) -> jax.Array:
    """`nn.InstanceNorm2d` without affine parameters: per sample and channel over H, W (biased variance).

    (N, H, W, C) -> the same shape and dtype; statistics in float32.  The gradient keeps x in its own dtype
    and the (N, 1, 1, C) statistics, and recomputes x_hat: dx = r (g - mean(g) - x_hat mean(g x_hat)),
    r = 1 / sqrt(var + eps).  Autodiff kept x - mean in float32 instead, twice the bytes of a bfloat16 x,
    and XLA kept the forward's float32 copy of x alive for the backward's (together 0.27 GB of a 160 x 352
    RAFT-Stereo fine-tuning step's temporaries, in `fnet` at full resolution).
    """
    xf, mean, r = _instance_stats(x, eps)
    return ((xf - mean) * r).astype(x.dtype)


def _instance_norm_fwd(x, eps):
    xf, mean, r = _instance_stats(x, eps)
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


def norm2d(norm_fn: str, *, groups: int = 1, train: bool = False, dtype: Dtype = jnp.float32,
           name: str | None = None):
    """The reference's `norm_fn` choices as a callable on NHWC arrays.

    'batch' (running statistics unless `train`, then the batch's, updating `batch_stats` with PyTorch's
    momentum 0.1), 'group' (`groups` groups), 'instance' (no parameters) or 'none'.  The module gets
    `name` itself (no wrapper), so its parameters sit at the reference's path (`norm1.scale` <-> `norm1.weight`).
    """
    if norm_fn == "batch":
        return nn.BatchNorm(use_running_average=not train, momentum=0.9, epsilon=1e-5, dtype=dtype,
                            param_dtype=jnp.float32, scale_init=declared("ones"), bias_init=declared("zeros"),
                            name=name)
    if norm_fn == "group":
        return nn.GroupNorm(num_groups=groups, epsilon=1e-5, dtype=dtype, param_dtype=jnp.float32,
                            scale_init=declared("ones"), bias_init=declared("zeros"), name=name)
    if norm_fn == "instance":
        return instance_norm
    if norm_fn == "none":
        return lambda x: x
    raise ValueError(f"norm_fn must be batch, instance, group or none, got {norm_fn!r}")
