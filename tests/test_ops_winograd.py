"""Winograd F(2x2, 3x3) / F(4x4, 3x3) equals `conv_nhwc(..., stride=1, padding=1)`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgbnir_jax.models.layers import conv_nhwc
from rgbnir_jax.ops.winograd import winograd_conv3x3, winograd_matrices


def _inputs(shape, cout, seed=0):
    rng = np.random.default_rng(seed)
    cin = shape[-1]
    x = rng.standard_normal(shape).astype(np.float32)
    k = (rng.standard_normal((3, 3, cin, cout)) / np.sqrt(9 * cin)).astype(np.float32)
    b = (0.1 * rng.standard_normal(cout)).astype(np.float32)
    return jnp.asarray(x), jnp.asarray(k), jnp.asarray(b)


SHAPES = [
    ((1, 8, 8, 16), 8),
    ((1, 7, 9, 5), 3),      # odd H, W; Cin not a multiple of 8
    ((2, 11, 6, 12), 7),    # batch 2
    ((1, 1, 1, 4), 2),      # smaller than one tile
    ((2, 13, 10, 33), 16),  # odd H, Cin 33
]


@pytest.mark.parametrize("shape,cout,tile", [(s, c, 2) for s, c in SHAPES] + [(s, c, 4) for s, c in SHAPES[1:3]])
def test_float32_matches_conv(shape, cout, tile):
    x, k, b = _inputs(shape, cout)
    ref = np.asarray(conv_nhwc(x, k, b, stride=1, padding=1))
    y = np.asarray(jax.jit(lambda x, k, b: winograd_conv3x3(x, k, b, tile=tile))(x, k, b))
    assert y.shape == ref.shape and y.dtype == np.float32
    scale = max(1.0, float(np.abs(ref).max()))
    np.testing.assert_allclose(y, ref, atol=(1e-5 if tile == 2 else 1e-4) * scale, rtol=0)


@pytest.mark.parametrize("band", [3])
def test_banded_loop_matches(band):
    x, k, b = _inputs((2, 13, 10, 33), 16, seed=1)
    ref = np.asarray(conv_nhwc(x, k, b, stride=1, padding=1))
    y = np.asarray(jax.jit(lambda x, k, b: winograd_conv3x3(x, k, b, tile=2, band=band))(x, k, b))
    np.testing.assert_allclose(y, ref, atol=1e-5 * max(1.0, float(np.abs(ref).max())), rtol=0)


def test_no_bias():
    x, k, _ = _inputs((1, 6, 5, 8), 4)
    ref = np.asarray(conv_nhwc(x, k, None, stride=1, padding=1))
    np.testing.assert_allclose(np.asarray(winograd_conv3x3(x, k)), ref, atol=1e-5, rtol=0)


@pytest.mark.parametrize("shape,cout", [((2, 9, 17, 40), 8)])
def test_bfloat16_matches_conv(shape, cout):
    x, k, b = _inputs(shape, cout)
    xb = x.astype(jnp.bfloat16)
    # reference: the float32 convolution of the same bfloat16-rounded inputs
    ref = np.asarray(conv_nhwc(xb.astype(jnp.float32), k.astype(jnp.bfloat16).astype(jnp.float32), b,
                               stride=1, padding=1))
    y = jax.jit(lambda x, k, b: winograd_conv3x3(x, k, b, tile=2))(xb, k, b)
    assert y.dtype == jnp.bfloat16 and y.shape == ref.shape
    scale = float(np.abs(ref).max())
    np.testing.assert_allclose(np.asarray(y.astype(jnp.float32)), ref, atol=2e-2 * scale, rtol=0)
    # no worse than XLA's own bfloat16 convolution by more than a small margin
    direct = np.asarray(conv_nhwc(xb, k, b, stride=1, padding=1).astype(jnp.float32))
    assert np.abs(np.asarray(y.astype(jnp.float32)) - ref).max() <= 2 * np.abs(direct - ref).max() + 1e-6


def test_transform_identity():
    """A^T [(G g G^T) . (B^T d B)] A is the valid 3x3 correlation of one (m+2)^2 tile."""
    rng = np.random.default_rng(3)
    for m in (2, 4):
        bt, g, at = winograd_matrices(m)
        d = rng.standard_normal((m + 2, m + 2))
        f = rng.standard_normal((3, 3))
        y = at @ ((g @ f @ g.T) * (bt @ d @ bt.T)) @ at.T
        ref = np.array([[np.sum(d[i:i + 3, j:j + 3] * f) for j in range(m)] for i in range(m)])
        np.testing.assert_allclose(y, ref, atol=1e-10)


def test_rejects_bad_arguments():
    x, k, _ = _inputs((1, 4, 4, 4), 2)
    with pytest.raises(ValueError):
        winograd_conv3x3(x, k, tile=3)
    with pytest.raises(ValueError):
        winograd_conv3x3(x, jnp.zeros((5, 5, 4, 2)))
