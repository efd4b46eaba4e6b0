"""`rgbnir_jax.ops.cpu_conv.conv2d` (the cpu kernels' convolution, AMX formulations on): XLA's convolution
forward, hand-written gradients that equal autodiff's."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from rgbnir_jax.ops import cpu_conv
from tolerance import BFLOAT16_REL, assert_close

DN = ("NHWC", "HWIO", "NHWC")


def _plain(x, k, stride, padding):
    return jax.lax.conv_general_dilated(x, k, (stride, stride), ((padding, padding), (padding, padding)),
                                        dimension_numbers=DN)


def _inputs(shape, k, cout, seed=0, dtype=np.float32):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(shape).astype(dtype)
    w = (rng.standard_normal((k, k, shape[-1], cout)) / np.sqrt(k * k * shape[-1])).astype(dtype)
    return jnp.asarray(x), jnp.asarray(w)


CASES = [  # (x shape, kernel size, cout, stride, padding)
    ((1, 9, 11, 8), 3, 6, 1, 1),
    ((2, 7, 6, 5), 3, 4, 1, 1),     # batch 2, odd sizes
    ((1, 8, 8, 4), 1, 7, 1, 0),     # 1x1
    ((1, 12, 10, 2), 7, 5, 1, 3),   # 7x7 (motion encoder's convf1)
    ((1, 6, 7, 3), 3, 2, 1, 0),     # valid padding
    ((1, 6, 7, 3), 3, 2, 1, 2),     # padding k - 1 (full)
    ((1, 9, 10, 4), 3, 5, 2, 1),    # stride 2: polyphase input gradient, strided windows
    ((1, 8, 8, 4), 1, 3, 2, 0),     # stride-2 1x1 shortcut (a phase with no taps)
    ((2, 11, 13, 3), 7, 4, 2, 3),   # the stem's 7x7 stride 2, odd sizes, batch 2
    ((1, 10, 9, 5), 3, 3, 2, 0),    # stride 2, valid padding
    ((1, 12, 11, 4), 3, 2, 3, 1),   # stride 3
    ((1, 9, 8, 4), 5, 3, 2, 4),     # stride 2, padding k - 1
    ((1, 5, 6, 96), 3, 4, 1, 1),    # wide enough for the per-tap weight gradient
    ((2, 4, 5, 128), 1, 8, 1, 0),   # per-tap, 1x1, batch 2
    ((1, 5, 4, 100), 3, 3, 1, 0),   # per-tap, valid padding
]


@pytest.mark.parametrize("shape,k,cout,stride,padding", CASES)
def test_forward_is_xla_convolution(shape, k, cout, stride, padding):
    x, w = _inputs(shape, k, cout)
    y = cpu_conv.conv2d(x, w, stride, padding)
    np.testing.assert_array_equal(np.asarray(y), np.asarray(_plain(x, w, stride, padding)))


@pytest.mark.parametrize("shape,k,cout,stride,padding", CASES)
def test_gradients_match_autodiff(shape, k, cout, stride, padding):
    x, w = _inputs(shape, k, cout, seed=1)
    out_shape = jax.eval_shape(lambda: _plain(x, w, stride, padding)).shape
    g = jnp.asarray(np.random.default_rng(2).standard_normal(out_shape).astype(np.float32))
    loss = lambda f: (lambda x, w: jnp.sum(f(x, w, stride, padding) * g))
    ours = jax.jit(jax.grad(loss(cpu_conv.conv2d), argnums=(0, 1)))(x, w)
    ref = jax.jit(jax.grad(loss(_plain), argnums=(0, 1)))(x, w)
    for a, b in zip(ours, ref):
        assert a.shape == b.shape and a.dtype == b.dtype
        assert_close(a, b)


@pytest.mark.parametrize("shape,k,cout,stride,padding", [CASES[i] for i in (0, 2, 3, 6, 8, 10, 12, 14)])
def test_gradients_finite_differences(shape, k, cout, stride, padding):
    x, w = _inputs(shape, k, cout, seed=3, dtype=np.float64)
    with jax.enable_x64(True):
        x, w = jnp.asarray(x, jnp.float64), jnp.asarray(w, jnp.float64)
        check_grads(lambda x, w: cpu_conv.conv2d(x, w, stride, padding), (x, w), order=1, modes=("rev",),
                    atol=1e-6, rtol=1e-6)


def test_gradients_inside_scan_and_only_needed_ones():
    """In a scanned loop (where the custom input gradient matters) with the kernel a non-differentiated constant."""
    x, w = _inputs((1, 10, 12, 8), 3, 8, seed=4)

    def run(conv):
        def loss(x):
            def body(h, _):
                return jnp.tanh(conv(h, w, 1, 1)) + h, None
            return jnp.sum(jax.lax.scan(body, x, None, length=3)[0] ** 2)
        return jax.jit(jax.value_and_grad(loss))(x)

    (l1, g1), (l2, g2) = run(cpu_conv.conv2d), run(_plain)
    assert_close(l1, l2)
    assert_close(g1, g2)


@pytest.mark.parametrize("cin", [4, 96])
def test_bfloat16_gradients_dtype(cin):
    x, w = _inputs((1, 6, 6, cin), 3, 4, seed=6)
    x, w = x.astype(jnp.bfloat16), w.astype(jnp.bfloat16)
    gx, gw = jax.grad(lambda x, w: jnp.sum(cpu_conv.conv2d(x, w, 1, 1).astype(jnp.float32)), argnums=(0, 1))(x, w)
    assert gx.dtype == jnp.bfloat16 and gw.dtype == jnp.bfloat16
    rx, rw = jax.grad(lambda x, w: jnp.sum(_plain(x.astype(jnp.float32), w.astype(jnp.float32), 1, 1)),
                      argnums=(0, 1))(x, w)
    assert_close(gx, rx, rel=BFLOAT16_REL)
    assert_close(gw, rw, rel=BFLOAT16_REL)


@pytest.mark.parametrize("shape,k,cout,stride,padding", [CASES[i] for i in (0, 6, 8, 12)])
@pytest.mark.parametrize("wrt", [0, 1])
def test_one_sided_gradients(shape, k, cout, stride, padding, wrt):
    """Only x or only the kernel differentiated (the other a constant: symbolic zero, no residual kept for it)."""
    x, w = _inputs(shape, k, cout, seed=7)
    out_shape = jax.eval_shape(lambda: _plain(x, w, stride, padding)).shape
    g = jnp.asarray(np.random.default_rng(8).standard_normal(out_shape).astype(np.float32))

    def grad(f):
        if wrt == 0:
            return jax.jit(jax.grad(lambda x: jnp.sum(jnp.sin(f(x, w, stride, padding)) * g)))(x)
        return jax.jit(jax.grad(lambda w: jnp.sum(jnp.sin(f(x, w, stride, padding)) * g)))(w)

    assert_close(grad(cpu_conv.conv2d), grad(_plain))


def test_frozen_kernel_keeps_no_input_residual():
    """Differentiating x alone through a loop of (linear) convolutions stores no per-iteration conv input."""
    x, w = _inputs((1, 16, 16, 8), 3, 8, seed=9)

    def loss(x, conv):
        def body(h, _):
            return conv(h, w, 1, 1) * 0.5, None
        return jnp.sum(jax.lax.scan(body, x, None, length=4)[0])

    value, vjp = jax.vjp(lambda x: loss(x, cpu_conv.conv2d), x)
    stacked = [r for r in jax.tree_util.tree_leaves(vjp) if getattr(r, "shape", ())[:1] == (4,)]
    assert not stacked, [r.shape for r in stacked]
    ref = jax.grad(lambda x: loss(x, _plain))(x)
    assert_close(vjp(jnp.ones_like(value))[0], ref)

    # and the kernel differentiated too: then every iteration's input is kept (for the weight gradient)
    _, vjp_w = jax.vjp(lambda x, w: jnp.sum(jax.lax.scan(lambda h, _: (cpu_conv.conv2d(h, w, 1, 1) * 0.5, None), x,
                                                          None, length=4)[0]), x, w)
    assert any(getattr(r, "shape", ()) == (4, 1, 16, 16, 8) for r in jax.tree_util.tree_leaves(vjp_w))


# bfloat16: every kernel `forward_conv` picks (1x1 product, per-tap products, Winograd whole and in bands, XLA)
# and its hand-written gradients, against float32 autodiff of the plain convolution on the same rounded inputs.
BF16_CASES = [  # (x shape, kernel size, cout, padding, the path forward_conv takes)
    ((1, 6, 7, 40), 1, 24, 0, "1x1 product"),
    ((1, 20, 30, 64), 3, 32, 1, "per-tap (<= 1024 positions)"),
    ((1, 36, 60, 64), 3, 16, 1, "winograd whole"),
    ((1, 66, 70, 64), 3, 8, 1, "winograd bands"),
    ((1, 9, 10, 128), 5, 6, 2, "per-tap, 5x5"),
    ((1, 9, 10, 16), 3, 6, 1, "xla (narrow)"),
]


@pytest.mark.parametrize("shape,k,cout,padding,path", BF16_CASES)
def test_bfloat16_paths_forward_and_gradients(shape, k, cout, padding, path):
    x, w = _inputs(shape, k, cout, seed=10)
    x, w = x.astype(jnp.bfloat16), w.astype(jnp.bfloat16)
    x32, w32 = x.astype(jnp.float32), w.astype(jnp.float32)
    y = cpu_conv.conv2d(x, w, 1, padding)
    ref = _plain(x32, w32, 1, padding)
    assert y.dtype == jnp.bfloat16 and y.shape == ref.shape
    assert_close(y, ref, rel=BFLOAT16_REL)

    g = jnp.asarray(np.random.default_rng(11).standard_normal(ref.shape).astype(np.float32))
    gx, gw = jax.jit(jax.grad(lambda x, w: jnp.sum(cpu_conv.conv2d(x, w, 1, padding).astype(jnp.float32) * g),
                              argnums=(0, 1)))(x, w)
    rx, rw = jax.grad(lambda x, w: jnp.sum(_plain(x, w, 1, padding) * g), argnums=(0, 1))(x32, w32)
    assert gx.dtype == jnp.bfloat16 and gw.dtype == jnp.bfloat16
    for ours, want in ((gx, rx), (gw, rw)):
        assert_close(ours, want, rel=BFLOAT16_REL)


@pytest.mark.parametrize("shape,k,cout,stride,padding", [((1, 24, 30, 64), 3, 96, 2, 1),
                                                        ((2, 12, 14, 96), 1, 128, 2, 0)])
def test_bfloat16_strided_gradients(shape, k, cout, stride, padding):
    """Stride 2 in bfloat16: the phase convolutions take `forward_conv`'s bfloat16 kernels (per-tap products
    from 64 channels), against float32 autodiff of the plain convolution on the same rounded inputs."""
    x, w = _inputs(shape, k, cout, seed=13)
    x, w = x.astype(jnp.bfloat16), w.astype(jnp.bfloat16)
    x32, w32 = x.astype(jnp.float32), w.astype(jnp.float32)
    out_shape = jax.eval_shape(lambda: _plain(x32, w32, stride, padding)).shape
    g = jnp.asarray(np.random.default_rng(14).standard_normal(out_shape).astype(np.float32))
    gx, gw = jax.jit(jax.grad(lambda x, w: jnp.sum(cpu_conv.conv2d(x, w, stride, padding).astype(jnp.float32) * g),
                              argnums=(0, 1)))(x, w)
    rx, rw = jax.grad(lambda x, w: jnp.sum(_plain(x, w, stride, padding) * g), argnums=(0, 1))(x32, w32)
    assert gx.dtype == jnp.bfloat16 and gw.dtype == jnp.bfloat16
    for ours, want in ((gx, rx), (gw, rw)):
        assert_close(ours, want, rel=BFLOAT16_REL)


def test_strided_gradient_keeps_no_input_for_the_input_gradient():
    """With the kernel frozen, a stride-2 convolution's input gradient needs no copy of x (JAX's rule did)."""
    x, w = _inputs((1, 16, 16, 8), 3, 8, seed=15)
    _, vjp = jax.vjp(lambda x: cpu_conv.conv2d(x, w, 2, 1), x)
    assert not [r for r in jax.tree_util.tree_leaves(vjp) if getattr(r, "shape", None) == x.shape]


def test_bfloat16_gradients_equal_autodiff_of_the_same_forward():
    """The custom backward of the Winograd path equals JAX's own differentiation of `forward_conv` (the
    same arithmetic), well inside bfloat16's rounding."""
    x, w = _inputs((1, 36, 60, 64), 3, 16, seed=12)
    x, w = x.astype(jnp.bfloat16), w.astype(jnp.bfloat16)
    loss = lambda f: (lambda x, w: jnp.sum(jnp.sin(f(x, w, 1, 1).astype(jnp.float32))))
    ours = jax.jit(jax.grad(loss(cpu_conv.conv2d), argnums=(0, 1)))(x, w)
    auto = jax.jit(jax.grad(loss(cpu_conv.forward_conv), argnums=(0, 1)))(x, w)
    for a, b in zip(ours, auto):
        assert_close(a, b, rel=BFLOAT16_REL)


def test_bfloat16_inputs_kept_for_the_weight_gradient_are_stacked_as_bits():
    """In a scan, the inputs kept for the weight gradient are stacked as uint16 bits (`residual_bits`): XLA's
    CPU backend would update a bfloat16 stack through a float32 copy of all of it at every iteration."""
    x, w = _inputs((1, 6, 6, 8), 3, 8, seed=16)
    x, w = x.astype(jnp.bfloat16), w.astype(jnp.bfloat16)
    loss = lambda x, w: jnp.sum(jax.lax.scan(lambda h, _: (cpu_conv.conv2d(h, w, 1, 1), None), x, None, length=3)[0]
                                .astype(jnp.float32))
    _, vjp = jax.vjp(loss, x, w)
    stacked = [r for r in jax.tree_util.tree_leaves(vjp) if getattr(r, "shape", ()) == (3, 1, 6, 6, 8)]
    assert stacked and all(r.dtype == jnp.uint16 for r in stacked), [(r.shape, r.dtype) for r in stacked]
    ours = jax.grad(loss, argnums=(0, 1))(x, w)
    ref = jax.grad(lambda x, w: loss(x.astype(jnp.float32), w.astype(jnp.float32)), argnums=(0, 1))(x, w)
    for a, b in zip(ours, ref):
        assert_close(a, b, rel=BFLOAT16_REL)
