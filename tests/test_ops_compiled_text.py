"""Tests that read compiled programs (HLO text) or traced residuals' layout, not values: they pin how the cpu
kernels lower on XLA's CPU backend, so they skip on any other backend and may need updating with jaxlib.
The values these kernels compute are tested in test_ops_cpu_conv.py and test_ops_kernels.py."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgbnir_jax.ops import cpu_conv

pytestmark = pytest.mark.skipif(jax.default_backend() != "cpu", reason="about XLA's CPU backend's compiled text")


def _inputs(shape, k, cout, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(shape).astype(np.float32)
    w = (rng.standard_normal((k, k, shape[-1], cout)) / np.sqrt(k * k * shape[-1])).astype(np.float32)
    return jnp.asarray(x), jnp.asarray(w)


def test_compiled_text_input_gradient_is_a_forward_convolution_in_a_loop():
    """The backward loop's convolution has the forward layout (01io kernel), never the transposed 01oi one."""
    x, w = _inputs((1, 10, 12, 8), 3, 8, seed=5)

    def loss(x):
        def body(h, _):
            return jnp.tanh(cpu_conv.conv2d(h, w, 1, 1)), None
        return jnp.sum(jax.lax.scan(body, x, None, length=2)[0])

    hlo = jax.jit(jax.grad(loss)).lower(x).compile().as_text()
    assert "01oi" not in hlo


def test_compiled_text_bfloat16_weight_gradient_products_are_canonical():
    """The per-tap weight gradient multiplies (Cout, P) x (P, Cin): no product contracts both operands' leading
    axis.  Written as window^T @ g, XLA's CPU backend had no bfloat16 kernel for it, widened all nine windows to
    float32 and built them early in the forward pass (3-5x slower, 0.24 GB of the 160 x 352 step's peak)."""
    x, w = _inputs((1, 12, 16, 128), 3, 128, seed=9)
    x, w = x.astype(jnp.bfloat16), w.astype(jnp.bfloat16)
    grad = jax.jit(jax.grad(lambda w, x: jnp.sum(cpu_conv.conv2d(x, w, 1, 1).astype(jnp.float32))))
    dots = [line for line in grad.lower(w, x).compile().as_text().splitlines() if " dot(" in line]
    assert len(dots) == 9
    assert not [d for d in dots if "lhs_contracting_dims={0}" in d and "rhs_contracting_dims={0}" in d], dots[0]
