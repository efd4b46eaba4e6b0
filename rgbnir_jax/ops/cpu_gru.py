"""The CPU kernels' ConvGRU gate arithmetic: the plain results, gradients written by hand.

`gru_gates` and `gru_blend` compute what `ops.xla.gru_gates` / `gru_blend` compute.  Their backward keeps
four arrays per GRU (z, r, q, h; autodiff keeps eight), in `keep_dtype` (bfloat16 for a bfloat16 model,
stored as bits, `ops.residual_bits`), which is what the refinement loop's scan stacks per iteration.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from rgbnir_jax.ops.residual_bits import from_bits, to_bits
from rgbnir_jax.ops.xla import sigmoid_gates


def _keep(x, dtype):
    """A residual as stored for the backward: bfloat16 bits for bfloat16 models, else unchanged."""
    return to_bits(x.astype(jnp.bfloat16)) if dtype == jnp.bfloat16 else x


def _unkeep(x):
    return from_bits(x).astype(jnp.float32)


@functools.partial(jax.custom_vjp, nondiff_argnums=(4,))
def gru_gates(zr, cz, cr, h, keep_dtype):
    """z = sigmoid(zr[..., :C] + cz), r = sigmoid(zr[..., C:] + cr); returns (z, r * h), float32."""
    z, r = sigmoid_gates(zr, cz, cr, h.shape[-1])
    return z, r * h.astype(jnp.float32)


def _gates_fwd(zr, cz, cr, h, keep_dtype):
    z, r = sigmoid_gates(zr, cz, cr, h.shape[-1])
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
    """h' = (1 - z) h + z tanh(q_pre + cq), float32."""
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
