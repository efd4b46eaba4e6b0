"""The reference's `ResidualBlock` (core/extractor.py), NHWC."""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgbnir_jax.models.layers import conv2d, norm2d
from rgbnir_jax.ops import XLA, Kernels


class ResidualBlock(nn.Module):
    """conv3x3(stride) -> norm -> relu -> conv3x3 -> norm -> relu, plus a shortcut; relu of the sum.

    The shortcut is conv1x1(stride) -> norm (`downsample.0`, `norm3`) when the stride or width changes.
    Group norm uses `planes // 8` groups.  (N, H, W, in_planes) -> (N, H / stride, W / stride, planes).
    """

    in_planes: int
    planes: int
    norm_fn: str = "group"
    stride: int = 1
    train: bool = False
    dtype: Any = jnp.float32
    init: str = "torch"  # the convolutions' weight initialisation (`rgbnir_jax.models.init`)
    kernels: Kernels = XLA

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        dk = dict(dtype=self.dtype, kernels=self.kernels)
        norm = lambda name: norm2d(self.norm_fn, groups=self.planes // 8, train=self.train, name=name, **dk)
        y = conv2d(self.planes, 3, stride=self.stride, init=self.init, name="conv1", **dk)(x)
        y = nn.relu(norm("norm1")(y))
        y = conv2d(self.planes, 3, init=self.init, name="conv2", **dk)(y)
        y = nn.relu(norm("norm2")(y))
        if self.stride != 1 or self.in_planes != self.planes:
            x = conv2d(self.planes, 1, stride=self.stride, init=self.init, name="downsample.0", **dk)(x)
            x = norm("norm3")(x)
        return nn.relu(x + y)


class ResidualHead(nn.Module):
    """ResidualBlock(C, C, instance) then conv3x3 C -> `features` (modules `0`, `1`): the realtime model's
    shared-backbone head `conv2` (128 -> 256) and the feature-fusion model's `conv_pyramid` (256 -> 128)."""

    features: int
    dtype: Any = jnp.float32
    kernels: Kernels = XLA

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        c = x.shape[-1]
        x = ResidualBlock(c, c, "instance", 1, dtype=self.dtype, kernels=self.kernels, name="0")(x)
        return conv2d(self.features, 3, dtype=self.dtype, kernels=self.kernels, name="1")(x)
