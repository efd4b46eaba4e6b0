"""The ConvGRU's hand-written gate gradients (`gru_gates`, `gru_blend`) against autodiff of the plain formulas."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgbnir_jax.ops.cpu_gru import gru_blend, gru_gates
from tolerance import BFLOAT16_REL, assert_close

C = 5


def _plain_gates(zr, cz, cr, h):
    z = jax.nn.sigmoid(zr[..., :C] + cz)
    r = jax.nn.sigmoid(zr[..., C:] + cr)
    return z, r * h


def _plain_blend(q_pre, cq, h, z):
    return (1 - z) * h + z * jnp.tanh(q_pre + cq)


def _arrays(*shapes, seed=0):
    rng = np.random.default_rng(seed)
    return [jnp.asarray(rng.standard_normal(s).astype(np.float32)) for s in shapes]


def _loss(fn, weights):
    def loss(*args):
        outs = fn(*args)
        outs = outs if isinstance(outs, tuple) else (outs,)
        return sum(jnp.sum(jnp.sin(o) * w) for o, w in zip(outs, weights))
    return loss


@pytest.mark.parametrize("keep", [jnp.float32, jnp.bfloat16])
def test_gates_gradients_match_autodiff(keep):
    zr, cz, cr, h = _arrays((2, 4, 6, 2 * C), (2, 4, 6, C), (2, 4, 6, C), (2, 4, 6, C))
    w = _arrays((2, 4, 6, C), (2, 4, 6, C), seed=1)
    values = gru_gates(zr, cz, cr, h, keep)
    for a, b in zip(values, _plain_gates(zr, cz, cr, h)):
        assert_close(a, b)
    ours = jax.grad(_loss(lambda *a: gru_gates(*a, keep), w), argnums=(0, 1, 2, 3))(zr, cz, cr, h)
    ref = jax.grad(_loss(_plain_gates, w), argnums=(0, 1, 2, 3))(zr, cz, cr, h)
    rel = 1e-5 if keep == jnp.float32 else BFLOAT16_REL  # bfloat16-kept activations: bfloat16-sized errors
    for a, b in zip(ours, ref):
        assert a.shape == b.shape and a.dtype == b.dtype
        assert_close(a, b, rel=rel)


@pytest.mark.parametrize("keep", [jnp.float32, jnp.bfloat16])
def test_blend_gradients_match_autodiff(keep):
    q_pre, cq, h = _arrays((1, 3, 7, C), (1, 3, 7, C), (1, 3, 7, C), seed=2)
    z = jax.nn.sigmoid(_arrays((1, 3, 7, C), seed=3)[0])
    w = _arrays((1, 3, 7, C), seed=4)
    assert_close(gru_blend(q_pre, cq, h, z, keep), _plain_blend(q_pre, cq, h, z))
    ours = jax.grad(_loss(lambda *a: gru_blend(*a, keep), w), argnums=(0, 1, 2, 3))(q_pre, cq, h, z)
    ref = jax.grad(_loss(_plain_blend, w), argnums=(0, 1, 2, 3))(q_pre, cq, h, z)
    rel = 1e-5 if keep == jnp.float32 else BFLOAT16_REL
    for a, b in zip(ours, ref):
        assert_close(a, b, rel=rel)


def test_bfloat16_inputs_get_bfloat16_cotangents_and_integer_residuals():
    zr, cz, cr, h = _arrays((1, 2, 3, 2 * C), (1, 2, 3, C), (1, 2, 3, C), (1, 2, 3, C), seed=5)
    zr, cz, cr = zr.astype(jnp.bfloat16), cz.astype(jnp.bfloat16), cr.astype(jnp.bfloat16)
    (z, rh), vjp = jax.vjp(lambda *a: gru_gates(*a, jnp.bfloat16), zr, cz, cr, h)
    assert z.dtype == rh.dtype == jnp.float32
    kept = [leaf for leaf in jax.tree_util.tree_leaves(vjp) if getattr(leaf, "size", 0) > 1]
    assert kept and all(leaf.dtype == jnp.uint16 for leaf in kept), [leaf.dtype for leaf in kept]
    grads = vjp((jnp.ones_like(z), jnp.ones_like(rh)))
    assert [g.dtype for g in grads] == [jnp.bfloat16, jnp.bfloat16, jnp.bfloat16, jnp.float32]
