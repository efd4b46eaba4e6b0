"""Feature and context encoders (the reference's `BasicEncoder`, `MultiBasicEncoder`), NHWC."""

from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgbnir_jax.models.layers import conv2d, norm2d
from rgbnir_jax.models.residual import ResidualBlock


class EncoderTrunk(nn.Module):
    """Stem (conv7x7 3->64, norm, relu) and layer1-3 (64, 96, 128 channels, two residual blocks each).

    Strides: conv1 1 + (n > 2), layer2 1 + (n > 1), layer3 1 + (n > 0), so (N, H, W, 3) ->
    (N, H / 2**n, W / 2**n, 128) for n = `downsample`.  Used as a mix-in by both encoders so the
    parameter paths are the reference's (`conv1`, `norm1`, `layer1.0`, ...).
    """

    def trunk(self, x: jax.Array) -> jax.Array:
        n = self.downsample
        x = conv2d(64, 7, stride=1 + (n > 2), dtype=self.dtype, name="conv1")(x)
        x = nn.relu(norm2d(self.norm_fn, groups=8, train=self.train, dtype=self.dtype, name="norm1")(x))
        x = self.layer("layer1", 64, 64, 1)(x)
        x = self.layer("layer2", 64, 96, 1 + (n > 1))(x)
        return self.layer("layer3", 96, 128, 1 + (n > 0))(x)

    def layer(self, name: str, in_planes: int, planes: int, stride: int):
        blocks = [ResidualBlock(in_planes, planes, self.norm_fn, stride, self.train, self.dtype, name=f"{name}.0"),
                  ResidualBlock(planes, planes, self.norm_fn, 1, self.train, self.dtype, name=f"{name}.1")]
        return lambda x: blocks[1](blocks[0](x))


class BasicEncoder(EncoderTrunk):
    """The matching-feature encoder `fnet`: trunk then conv1x1 128 -> `output_dim`."""

    output_dim: int = 128
    norm_fn: str = "batch"
    downsample: int = 3
    train: bool = False
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return conv2d(self.output_dim, 1, dtype=self.dtype, name="conv2")(self.trunk(x))


class MultiBasicEncoder(EncoderTrunk):
    """The context encoder `cnet`: trunk, then heads at three scales for each entry of `output_dim`.

    `output_dim` lists, per output kind (hidden state, context), the widths per level like the reference
    (`dims[2]` at 1/2**n, `dims[1]` at 1/2**(n+1), `dims[0]` at 1/2**(n+2)).  Returns, for each of the
    `num_layers` levels finest first, a tuple with one (N, h, w, width) array per output kind (before
    tanh / relu), and with `dual_inp` also the trunk's output for the whole batch (the realtime model's
    shared backbone); the heads then see only the first half of the batch (the left images).
    """

    output_dim: Sequence[Sequence[int]] = ((128, 128, 128),)
    norm_fn: str = "batch"
    downsample: int = 3
    train: bool = False
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, *, num_layers: int = 3, dual_inp: bool = False):
        trunk = self.trunk(x)
        levels = self.levels(trunk[: trunk.shape[0] // 2] if dual_inp else trunk, num_layers)
        return (levels, trunk) if dual_inp else levels

    def levels(self, x: jax.Array, num_layers: int):
        """The heads per level from the trunk's (N, h, w, 128) output: 1/2**n heads on it, then layer4 and
        its heads, then layer5 and the coarsest heads."""
        levels = [self.heads(x, "outputs08", 2, residual=True)]
        if num_layers >= 2:
            x = self.layer("layer4", 128, 128, 2)(x)
            levels.append(self.heads(x, "outputs16", 1, residual=True))
        if num_layers >= 3:
            x = self.layer("layer5", 128, 128, 2)(x)
            levels.append(self.heads(x, "outputs32", 0, residual=False))
        return levels

    def heads(self, x: jax.Array, name: str, dim_index: int, *, residual: bool):
        outs = []
        for i, dims in enumerate(self.output_dim):
            if residual:
                y = ResidualBlock(128, 128, self.norm_fn, 1, self.train, self.dtype, name=f"{name}.{i}.0")(x)
                outs.append(conv2d(dims[dim_index], 3, dtype=self.dtype, name=f"{name}.{i}.1")(y))
            else:
                outs.append(conv2d(dims[dim_index], 3, dtype=self.dtype, name=f"{name}.{i}")(x))
        return tuple(outs)
