"""Attentional feature fusion of RGB and NIR feature maps (the release's `net/fusion.py`), NHWC.

MS-CAM (Dai et al., "Attentional Feature Fusion", WACV 2021) gives a per-pixel, per-channel weight in (0, 1):
`M(x) = sigmoid(L(x) + G(x))`, with a local branch `L = BN(conv1x1(relu(BN(conv1x1_{C->C/r}(x)))))` and a
global branch `G`, the same layers after global average pooling.  The fusions built on it, and the trivial ones
the paper's ablation compares, are chosen by name through `make_fusion` (see `FUSIONS`).

Batch statistics.  Every batch norm here is the release's `BatchNorm2d(track_running_stats=False)`: it always
normalises with the statistics of the tensor it is given, at inference too.  `stats="batch"` (the default,
needed for parity) pools them over the whole batch, so one image's output depends on the others in it.
`stats="sample"` pools them per sample (for `views=2`, the stereo model's `[left_0..left_{N-1},
right_0..right_{N-1}]`, a sample is one pair, so for N = 1 both modes agree); with `views=1` the global branch
then normalises one value per channel and reduces to its bias (what the release would give for a batch of one,
which PyTorch refuses to compute).  `stats="device"` pools them per device of a data-parallel run (the
release's DistributedDataParallel without SyncBatchNorm): each view block split into `jax.device_count()`
consecutive groups, the trainer's shards; on one device it is "batch".
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgbnir_jax.models.init import declared
from rgbnir_jax.models.layers import KernelModule, conv2d
from rgbnir_jax.ops import XLA, Kernels

STATS_MODES = ("batch", "sample", "device")


class BatchStatNorm(nn.Module):
    """Batch norm that always uses the current statistics (no running averages), with affine scale/bias.

    x: (B, H, W, C).  `stats="batch"` reduces over (B, H, W); `stats="sample"` over each sample's (H, W) and
    its `views` (the batch is laid out as `views` blocks of B / views samples); `stats="device"` over each
    device's share of every view block.  Biased variance, as PyTorch.
    Statistics are computed in float32 whatever the input dtype.
    """

    eps: float = 1e-5
    stats: str = "batch"
    views: int = 1

    @nn.compact
    def __call__(self, x):
        c = x.shape[-1]
        scale = self.param("scale", declared("ones"), (c,), jnp.float32)
        bias = self.param("bias", declared("zeros"), (c,), jnp.float32)
        x32 = x.astype(jnp.float32)
        if self.stats == "batch":
            mean = jnp.mean(x32, axis=(0, 1, 2), keepdims=True)
            var = jnp.mean(jnp.square(x32 - mean), axis=(0, 1, 2), keepdims=True)
        elif self.stats in ("sample", "device"):
            b, h, w, _ = x32.shape
            n = b // self.views
            groups = n if self.stats == "sample" else jax.device_count()
            if n % groups:
                raise ValueError(f"stats='device': {n} samples per view do not split over {groups} devices")
            grouped = x32.reshape(self.views, groups, n // groups, h, w, c)
            mean = jnp.mean(grouped, axis=(0, 2, 3, 4), keepdims=True)
            var = jnp.mean(jnp.square(grouped - mean), axis=(0, 2, 3, 4), keepdims=True)
            mean = jnp.broadcast_to(mean, grouped.shape[:3] + mean.shape[3:]).reshape(b, 1, 1, c)
            var = jnp.broadcast_to(var, grouped.shape[:3] + var.shape[3:]).reshape(b, 1, 1, c)
        else:
            raise ValueError(f"stats must be one of {STATS_MODES}, got {self.stats!r}")
        y = (x32 - mean) / jnp.sqrt(var + self.eps) * scale + bias
        return y.astype(x.dtype)


# The release's initialisation of the branches' convolution weights (net/fusion.py; biases keep PyTorch's
# default, batch norms scale 1, bias 0): local kaiming_normal_(mode="fan_out", nonlinearity="relu"),
# global xavier_normal_ then x 0.1.
BRANCH_INIT = {"local": "kaiming_fan_out", "global": "xavier_normal_0.1"}


def _conv1x1(features: int, name: str, kernels: Kernels, init: str = "torch"):
    return conv2d(features, 1, padding=0, init=init, kernels=kernels, name=name)


class AttentionBranch(KernelModule):
    """One MS-CAM branch: conv1x1 C->C/r, BN, relu, conv1x1 C/r->C, BN.

    `branch="local"`: on (B,H,W,C) itself, BN eps 1e-5 -> (B,H,W,C).  `branch="global"`: on the spatial mean
    (computed in float32), BN eps 1e-3 -> (B,1,1,C).  Layer names `{branch}_conv1`, `{branch}_bn1`, ... as the
    release's; conv weights initialised as `BRANCH_INIT[branch]`.
    """

    branch: str
    channels: int
    _: dataclasses.KW_ONLY
    reduction: int = 4
    stats: str = "batch"
    views: int = 1

    @nn.compact
    def __call__(self, x):
        eps = 1e-5 if self.branch == "local" else 1e-3
        y = x if self.branch == "local" else jnp.mean(x.astype(jnp.float32), axis=(1, 2), keepdims=True)
        init = BRANCH_INIT[self.branch]
        y = _conv1x1(self.channels // self.reduction, f"{self.branch}_conv1", self.kernels, init)(y)
        y = nn.relu(BatchStatNorm(eps, self.stats, self.views, name=f"{self.branch}_bn1")(y))
        y = _conv1x1(self.channels, f"{self.branch}_conv2", self.kernels, init)(y)
        return BatchStatNorm(eps, self.stats, self.views, name=f"{self.branch}_bn2")(y)


class MSCAM(KernelModule):
    """Multi-scale channel attention `sigmoid(local(x) + global(x))`: (B,H,W,C) -> weights in (0,1), same shape."""

    channels: int
    _: dataclasses.KW_ONLY
    reduction: int = 4
    stats: str = "batch"
    views: int = 1

    @nn.compact
    def __call__(self, x):
        kw = dict(channels=self.channels, reduction=self.reduction, stats=self.stats, views=self.views,
                  kernels=self.kernels)
        return nn.sigmoid(AttentionBranch("local", **kw, name="local_attention")(x)
                          + AttentionBranch("global", **kw, name="global_attention")(x))


class _AttentionFusionBase(KernelModule):
    channels: int = 256
    reduction: int = 4
    _: dataclasses.KW_ONLY
    stats: str = "batch"
    views: int = 1

    def _cam(self, name: str) -> MSCAM:
        return MSCAM(self.channels, reduction=self.reduction, stats=self.stats, views=self.views,
                     kernels=self.kernels, name=name)

    def _balanced(self, rgb, nir):
        # Release: s = a_r + a_n + 1e-6; r' = rgb * a_r / s * 2; n' = nir * a_n / s * 2.
        a_r = self._cam("attention_rgb")(rgb)
        a_n = self._cam("attention_nir")(nir)
        s = a_r + a_n + 1e-6
        r = rgb * a_r / s * 2
        n = nir * a_n / s * 2
        w = self._cam("attention_fusion")(r + n)
        return r, n, w


class BAFF(_AttentionFusionBase):
    """bAFF, the released fusion: balanced attention, then `w * rgb + (1 - w) * nir` (w = M_fus(r' + n'))."""

    @nn.compact
    def __call__(self, rgb, nir):
        _, _, w = self._balanced(rgb, nir)
        return w * rgb + (1 - w) * nir


class AFF(_AttentionFusionBase):
    """AFF variant of the release: as bAFF but blends the re-weighted features, `w * r' + (1 - w) * n'`."""

    @nn.compact
    def __call__(self, rgb, nir):
        r, n, w = self._balanced(rgb, nir)
        return w * r + (1 - w) * n


class IAFF(_AttentionFusionBase):
    """Iterative AFF: `w1 = M1(rgb + nir)`, `w2 = M2(w1 rgb + (1 - w1) nir)`, out `w2 rgb + (1 - w2) nir`."""

    @nn.compact
    def __call__(self, rgb, nir):
        w1 = self._cam("attention_1")(rgb + nir)
        w2 = self._cam("attention_2")(w1 * rgb + (1 - w1) * nir)
        return w2 * rgb + (1 - w2) * nir


class ConcatFusion(KernelModule):
    """conv1x1 over the channel concatenation [rgb, nir]: 2C -> C."""

    channels: int = 256

    @nn.compact
    def __call__(self, rgb, nir):
        return _conv1x1(self.channels, "conv1", self.kernels)(jnp.concatenate([rgb, nir], axis=-1))


class _Elementwise(nn.Module):
    op: Callable[[Any, Any], Any]

    def __call__(self, rgb, nir):
        return self.op(rgb, nir)


FUSIONS = ("bAFF", "AFF", "iAFF", "ConCat", "add", "mul", "weight")
_ALIASES = {name.lower(): name for name in FUSIONS}
_ALIASES["concat"] = "ConCat"


def canonical_fusion_name(name: str) -> str:
    """The release's spelling of a fusion name (case-insensitive; `concat` accepted); ValueError if unknown."""
    if not isinstance(name, str) or name.lower() not in _ALIASES:
        raise ValueError(f"fusion must be one of {FUSIONS}, got {name!r}")
    return _ALIASES[name.lower()]


def make_fusion(name: str, channels: int = 256, *, reduction: int = 4, stats: str = "batch", views: int = 1,
                kernels: Kernels = XLA, module_name: str = "fusion") -> nn.Module:
    """The fusion module called `name` (one of `FUSIONS`), as a flax submodule named `module_name`.

    Call it as `fusion(rgb, nir)` with two (B, H, W, channels) maps; returns (B, H, W, channels).
    `add` = (rgb + nir) / 2, `mul` = rgb * nir, `weight` = 0.25 rgb + 0.75 nir (no parameters).
    """
    name = canonical_fusion_name(name)
    if stats not in STATS_MODES:
        raise ValueError(f"stats must be one of {STATS_MODES}, got {stats!r}")
    kw = dict(channels=channels, reduction=reduction, stats=stats, views=views, kernels=kernels, name=module_name)
    if name == "bAFF":
        return BAFF(**kw)
    if name == "AFF":
        return AFF(**kw)
    if name == "iAFF":
        return IAFF(**kw)
    if name == "ConCat":
        return ConcatFusion(channels, kernels=kernels, name=module_name)
    ops = {"add": lambda a, b: (a + b) / 2, "mul": lambda a, b: a * b,
           "weight": lambda a, b: a * 0.25 + b * 0.75}
    return _Elementwise(ops[name], name=module_name)
