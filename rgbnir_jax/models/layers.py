"""Convolutions and normalisations with PyTorch's semantics, NHWC.

Module names inside the models follow the reference's module paths, so that the '.'-joined flax path of a
parameter is the PyTorch key of the same tensor (`fnet.layer1.0.conv1` -> `kernel` <-> `weight`).
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

Dtype = Any


def conv2d(features: int, kernel_size: int, *, stride: int = 1, padding: int | None = None,
           dtype: Dtype = jnp.float32, name: str | None = None) -> nn.Conv:
    """`nn.Conv2d(in, features, kernel_size, stride, padding)`: symmetric zero padding (default k // 2)."""
    pad = kernel_size // 2 if padding is None else padding
    return nn.Conv(features, (kernel_size, kernel_size), strides=(stride, stride),
                   padding=((pad, pad), (pad, pad)), dtype=dtype, param_dtype=jnp.float32, name=name)


def instance_norm(x: jax.Array, eps: float = 1e-5) -> jax.Array:
    """`nn.InstanceNorm2d` without affine parameters: per sample and channel over H, W (biased variance)."""
    xf = x.astype(jnp.float32)
    mean = jnp.mean(xf, axis=(1, 2), keepdims=True)
    var = jnp.mean(jnp.square(xf - mean), axis=(1, 2), keepdims=True)
    return ((xf - mean) * jax.lax.rsqrt(var + eps)).astype(x.dtype)


def norm2d(norm_fn: str, *, groups: int = 1, train: bool = False, dtype: Dtype = jnp.float32,
           name: str | None = None):
    """The reference's `norm_fn` choices as a callable on NHWC arrays.

    'batch' (running statistics unless `train`, then the batch's, updating `batch_stats` with PyTorch's
    momentum 0.1), 'group' (`groups` groups), 'instance' (no parameters) or 'none'.  The module gets
    `name` itself (no wrapper), so its parameters sit at the reference's path (`norm1.scale` <-> `norm1.weight`).
    """
    if norm_fn == "batch":
        return nn.BatchNorm(use_running_average=not train, momentum=0.9, epsilon=1e-5, dtype=dtype,
                            param_dtype=jnp.float32, name=name)
    if norm_fn == "group":
        return nn.GroupNorm(num_groups=groups, epsilon=1e-5, dtype=dtype, param_dtype=jnp.float32, name=name)
    if norm_fn == "instance":
        return instance_norm
    if norm_fn == "none":
        return lambda x: x
    raise ValueError(f"norm_fn must be batch, instance, group or none, got {norm_fn!r}")
