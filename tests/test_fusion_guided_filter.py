"""The guided filter: the release's zero-padded borders, the normalised ones, against a direct numpy version."""

import jax.numpy as jnp
import numpy as np
import pytest

from rgbnir_jax.fusion.guided_filter import box_sum, guided_filter


def _numpy_guided(guide, src, r, eps, normalized):
    """Direct per-window definition (He et al. 2013, Eqs. 5-8) on (H, W) / (H, W, C) arrays."""
    h, w = guide.shape

    def mean(x):
        out = np.zeros_like(x)
        for i in range(h):
            for j in range(w):
                win = x[max(i - r, 0):i + r + 1, max(j - r, 0):j + r + 1]
                count = win.shape[0] * win.shape[1] if normalized else (2 * r + 1) ** 2
                out[i, j] = win.reshape((-1,) + x.shape[2:]).sum(0) / count
        return out

    g = guide[..., None]
    mi, mp = mean(g), mean(src)
    a = (mean(g * src) - mi * mp) / (mean(g * g) - mi * mi + eps)
    b = mp - a * mi
    return np.clip(mean(a) * g + mean(b), 0, 1)


@pytest.mark.parametrize("border", ["release", "normalized"])
def test_matches_the_direct_definition(border):
    rng = np.random.default_rng(0)
    guide = rng.uniform(0, 1, (9, 11)).astype(np.float64)
    src = np.clip(guide[..., None] * [0.8, 0.5, 1.1] + rng.normal(0, 0.05, (9, 11, 3)), 0, 1)
    expect = _numpy_guided(guide, src, 2, 1e-3, border == "normalized")
    got = guided_filter(jnp.asarray(guide[None, ..., None]), jnp.asarray(src[None]), 2, 1e-3, border=border)
    np.testing.assert_allclose(np.asarray(got[0]), expect, atol=2e-5)


def test_border_behaviour_on_a_constant_image():
    guide = jnp.full((1, 16, 16, 1), 0.5)
    src = jnp.full((1, 16, 16, 3), 0.8)
    normalized = np.asarray(guided_filter(guide, src, 5, 1e-6, border="normalized"))
    np.testing.assert_allclose(normalized, 0.8, atol=1e-5)
    release = np.asarray(guided_filter(guide, src, 5, 1e-6, border="release"))
    np.testing.assert_allclose(release[0, 5:11, 5:11], 0.8, atol=1e-5)  # interior: windows fully inside
    # Corner: a flat guide gives a = 0, b = mean(p) = 0.8 * 36 / 121 at pixels whose window covers 6 x 6 pixels,
    # and the corner output is the box mean of b over its own 6 x 6 window.
    assert release[0, 0, 0, 0] < 0.8 * 0.5


def test_box_sum_by_hand():
    x = jnp.arange(9.0).reshape(1, 3, 3, 1)
    np.testing.assert_allclose(np.asarray(box_sum(x, 1))[0, :, :, 0], [[8, 15, 12], [21, 36, 27], [20, 33, 24]])


def test_rejects_bad_arguments():
    with pytest.raises(ValueError, match="border"):
        guided_filter(jnp.zeros((1, 4, 4, 1)), jnp.zeros((1, 4, 4, 3)), border="reflect")
    with pytest.raises(ValueError, match="guide"):
        guided_filter(jnp.zeros((1, 4, 4, 3)), jnp.zeros((1, 4, 4, 3)))
