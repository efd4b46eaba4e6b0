"""The update operator: motion encoder, ConvGRUs, flow and mask heads (the reference's core/update.py)."""

from __future__ import annotations

import functools
from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgbnir_jax.models.init import declared
from rgbnir_jax.models.layers import conv2d, conv_nhwc
from rgbnir_jax.models.residual_bits import from_bits, to_bits
from rgbnir_jax.models.upsample import pool2x, resize_align_corners


class ConvWeights(nn.Module):
    """The `kernel` (k, k, in, out) and `bias` of a conv, for layers that combine several convs in one call."""

    features: int
    kernel_size: int
    in_features: int

    @nn.compact
    def __call__(self):
        k = self.kernel_size
        fan_in = k * k * self.in_features
        kernel = self.param("kernel", declared("torch", fan_in=fan_in), (k, k, self.in_features, self.features))
        bias = self.param("bias", declared("torch", fan_in=fan_in), (self.features,))
        return kernel, bias


def _conv(x, kernel, bias):
    return conv_nhwc(x, kernel, bias, padding=kernel.shape[0] // 2)


def _keep(x, dtype):
    """A residual as stored for the backward: in bfloat16 (as its bits, `residual_bits`) for bfloat16 models."""
    return to_bits(x.astype(jnp.bfloat16)) if dtype == jnp.bfloat16 else x


def _unkeep(x):
    return from_bits(x).astype(jnp.float32)


def _sigmoid_gates(zr, cz, cr, c):
    f32 = jnp.float32
    return (jax.nn.sigmoid(zr[..., :c].astype(f32) + cz.astype(f32)),
            jax.nn.sigmoid(zr[..., c:].astype(f32) + cr.astype(f32)))


@functools.partial(jax.custom_vjp, nondiff_argnums=(4,))
def gru_gates(zr, cz, cr, h, keep_dtype):
    """z = sigmoid(zr[..., :C] + cz), r = sigmoid(zr[..., C:] + cr); returns (z, r * h), float32.

    Hand-written gradient keeping z, r, h (in `keep_dtype`: float32, or bfloat16 for bfloat16 models)."""
    z, r = _sigmoid_gates(zr, cz, cr, h.shape[-1])
    return z, r * h.astype(jnp.float32)


def _gates_fwd(zr, cz, cr, h, keep_dtype):
    z, r = _sigmoid_gates(zr, cz, cr, h.shape[-1])
    dtypes = tuple(jnp.zeros((0,), a.dtype) for a in (zr, cz, cr, h))  # the cotangents' dtypes
    return (z, r * h.astype(jnp.float32)), (_keep(z, keep_dtype), _keep(r, keep_dtype), _keep(h, keep_dtype), dtypes)


def _gates_bwd(keep_dtype, res, g):
    z, r, h, (zr_t, cz_t, cr_t, h_t) = res
    z, r, h = _unkeep(z), _unkeep(r), _unkeep(h)
    gz, grh = g
    dz = gz * z * (1 - z)
    dr = grh * h * r * (1 - r)
    return (jnp.concatenate([dz, dr], axis=-1).astype(zr_t.dtype), dz.astype(cz_t.dtype), dr.astype(cr_t.dtype),
            (grh * r).astype(h_t.dtype))


gru_gates.defvjp(_gates_fwd, _gates_bwd)


@functools.partial(jax.custom_vjp, nondiff_argnums=(4,))
def gru_blend(q_pre, cq, h, z, keep_dtype):
    """h' = (1 - z) h + z tanh(q_pre + cq), float32; hand-written gradient keeping q, h, z (in `keep_dtype`)."""
    q = jnp.tanh(q_pre.astype(jnp.float32) + cq.astype(jnp.float32))
    return (1 - z) * h.astype(jnp.float32) + z * q


def _blend_fwd(q_pre, cq, h, z, keep_dtype):
    q = jnp.tanh(q_pre.astype(jnp.float32) + cq.astype(jnp.float32))
    out = (1 - z) * h.astype(jnp.float32) + z * q
    dtypes = tuple(jnp.zeros((0,), a.dtype) for a in (q_pre, cq, h, z))
    return out, (_keep(q, keep_dtype), _keep(h, keep_dtype), _keep(z, keep_dtype), dtypes)


def _blend_bwd(keep_dtype, res, g):
    q, h, z, (q_t, cq_t, h_t, z_t) = res
    q, h, z = _unkeep(q), _unkeep(h), _unkeep(z)
    dq = g * z * (1 - q * q)
    return dq.astype(q_t.dtype), dq.astype(cq_t.dtype), (g * (1 - z)).astype(h_t.dtype), (g * (q - h)).astype(z_t.dtype)


gru_blend.defvjp(_blend_fwd, _blend_bwd)


class ConvGRU(nn.Module):
    """`z = sig(convz[h, x] + cz); r = sig(convr[h, x] + cr); q = tanh(convq[r h, x] + cq)`;
    `h' = (1 - z) h + z q`.  convz and convr run as one convolution (same input).

    The convolutions run in `dtype`, the gate arithmetic and the returned hidden state in float32 whatever
    `dtype` is.  The gates' gradients are written by hand (`gru_gates`, `gru_blend`) so that the refinement
    loop's backward keeps four arrays per GRU (z, r, q, h; autodiff kept eight), in bfloat16 for a bfloat16
    model, stored as integers: XLA's CPU backend stacks a scan's bfloat16 residuals through a float32 copy
    of the whole stack at every iteration (its bfloat16 normalisation of dynamic-update-slice).
    """

    hidden_dim: int
    input_dim: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, h, cz, cr, cq, *x_list):
        x = jnp.concatenate([v.astype(self.dtype) for v in x_list], axis=-1)
        in_dim = self.hidden_dim + self.input_dim
        kz, bz = ConvWeights(self.hidden_dim, 3, in_dim, name="convz")()
        kr, br = ConvWeights(self.hidden_dim, 3, in_dim, name="convr")()
        kq, bq = ConvWeights(self.hidden_dim, 3, in_dim, name="convq")()
        h = h.astype(jnp.float32)
        hx = jnp.concatenate([h.astype(self.dtype), x], axis=-1)
        zr = _conv(hx, jnp.concatenate([kz, kr], axis=-1), jnp.concatenate([bz, br]))
        z, rh = gru_gates(zr, cz, cr, h, self.dtype)
        q_pre = _conv(jnp.concatenate([rh.astype(self.dtype), x], axis=-1), kq, bq)
        return gru_blend(q_pre, cq, h, z, self.dtype)


class BasicMotionEncoder(nn.Module):
    """Correlation features (36 ch) and flow (2 ch) -> 128 motion features (the last 2 are the flow)."""

    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, flow: jax.Array, corr: jax.Array) -> jax.Array:
        c = lambda f, k, name: conv2d(f, k, dtype=self.dtype, name=name)
        cor = nn.relu(c(64, 1, "convc1")(corr))
        cor = nn.relu(c(64, 3, "convc2")(cor))
        flo = nn.relu(c(64, 7, "convf1")(flow))
        flo = nn.relu(c(64, 3, "convf2")(flo))
        out = nn.relu(c(128 - 2, 3, "conv")(jnp.concatenate([cor, flo], axis=-1)))
        return jnp.concatenate([out, flow], axis=-1)


class FlowHead(nn.Module):
    """conv3x3 -> 256, relu, conv3x3 -> 2 (`flow_head.conv1`, `flow_head.conv2`)."""

    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x):
        x = nn.relu(conv2d(256, 3, dtype=self.dtype, name="conv1")(x))
        return conv2d(2, 3, dtype=self.dtype, name="conv2")(x)


class MaskHead(nn.Module):
    """conv3x3 -> 256, relu, conv1x1 -> `features` (`mask.0`, `mask.2`)."""

    features: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x):
        x = nn.relu(conv2d(256, 3, dtype=self.dtype, name="0")(x))
        return conv2d(self.features, 1, dtype=self.dtype, name="2")(x)


class BasicMultiUpdateBlock(nn.Module):
    """One refinement step over `n_gru_layers` GRU levels, finest first (`net[0]` at 1/2**n_downsample).

    `net` and `inp` are lists per level; `inp[i]` is the (cz, cr, cq) triple of that level.  Flags choose
    which GRUs run (the slow-fast schedule runs the coarse ones alone first).
    """

    hidden_dims: Sequence[int]
    n_gru_layers: int
    n_downsample: int
    dtype: Any = jnp.float32

    def setup(self):
        hd, n = self.hidden_dims, self.n_gru_layers
        self.encoder = BasicMotionEncoder(self.dtype)
        self.gru08 = ConvGRU(hd[2], 128 + hd[1] * (n > 1), self.dtype)
        self.gru16 = ConvGRU(hd[1], hd[0] * (n == 3) + hd[2], self.dtype)
        self.gru32 = ConvGRU(hd[0], hd[1], self.dtype)
        self.flow_head = FlowHead(self.dtype)
        self.mask = MaskHead(9 * 4 ** self.n_downsample, self.dtype)

    def __call__(self, net, inp, corr=None, flow=None, *, iter08=True, iter16=True, iter32=True):
        net = list(net)
        n = self.n_gru_layers
        if iter32:
            net[2] = self.gru32(net[2], *inp[2], pool2x(net[1]))
        if iter16:
            if n > 2:
                up = resize_align_corners(net[2], net[1].shape[1], net[1].shape[2])
                net[1] = self.gru16(net[1], *inp[1], pool2x(net[0]), up)
            else:
                net[1] = self.gru16(net[1], *inp[1], pool2x(net[0]))
        if iter08:
            motion = self.encoder(flow, corr)
            if n > 1:
                up = resize_align_corners(net[1], net[0].shape[1], net[0].shape[2])
                net[0] = self.gru08(net[0], *inp[0], motion, up)
            else:
                net[0] = self.gru08(net[0], *inp[0], motion)
        return net

    def delta_flow(self, net0: jax.Array) -> jax.Array:
        """(N, h, w) x-update of the flow from the finest hidden state (the y-update is discarded)."""
        return self.flow_head(net0)[..., 0].astype(jnp.float32)

    def upsample_mask(self, net0: jax.Array) -> jax.Array:
        """(N, h, w, 9 * 4**n_downsample) float32 convex-upsampling logits, scaled by 0.25 like the reference."""
        return 0.25 * self.mask(net0).astype(jnp.float32)
