"""RGB <-> HSV: known colours, agreement with colorsys, round trips, finite gradients on grey and black."""

import colorsys

import jax
import jax.numpy as jnp
import numpy as np

from rgbnir_jax.fusion.color import hsv_to_rgb, rgb_to_hsv


def test_known_colours():
    rgb = jnp.array([[255.0, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [0, 0, 0], [128, 128, 128]])
    hsv = np.asarray(rgb_to_hsv(rgb))
    np.testing.assert_allclose(hsv[:4, 0], [0, 120, 240, 60], atol=1e-4)
    np.testing.assert_allclose(hsv[:4, 1:], [[1, 255]] * 4, atol=1e-6)
    np.testing.assert_array_equal(hsv[4], [240, 0, 0])  # black: S = 0 where max == 0; H by the tie rule
    # grey: the release's tie rule gives H = 240 (blue wins) and S = 1e-10 / V
    np.testing.assert_allclose(hsv[5], [240, 1e-10 / 128, 128], rtol=1e-5)


def test_agrees_with_colorsys_and_round_trips():
    rgb = np.random.default_rng(0).uniform(0, 255, (200, 3)).astype(np.float32)
    hsv = np.asarray(rgb_to_hsv(jnp.asarray(rgb)))
    ref = np.array([colorsys.rgb_to_hsv(*(p / 255.0)) for p in rgb])
    np.testing.assert_allclose(hsv[:, 0], ref[:, 0] * 360, atol=2e-3)
    np.testing.assert_allclose(hsv[:, 1], ref[:, 1], atol=1e-5)
    np.testing.assert_allclose(hsv[:, 2], ref[:, 2] * 255, atol=1e-3)
    np.testing.assert_allclose(np.asarray(hsv_to_rgb(jnp.asarray(hsv))), rgb, atol=2e-3)


def test_hsv_to_rgb_sectors_by_hand():
    hsv = jnp.array([[30.0, 1.0, 200.0], [90.0, 0.5, 100.0], [300.0, 1.0, 10.0]])
    np.testing.assert_allclose(np.asarray(hsv_to_rgb(hsv)), [[200, 100, 0], [75, 100, 50], [10, 0, 10]], atol=1e-4)


def test_gradients_are_finite_on_grey_and_black():
    rgb = jnp.array([[0.0, 0.0, 0.0], [50.0, 50.0, 50.0], [255.0, 255.0, 255.0], [10.0, 10.0, 5.0]])

    def loss(x):
        hsv = rgb_to_hsv(x)
        out = hsv_to_rgb(hsv.at[:, 2].multiply(0.7))
        return jnp.sum(hsv) + jnp.sum(out)

    grad = np.asarray(jax.grad(loss)(rgb))
    assert np.all(np.isfinite(grad))
    assert np.abs(grad).max() < 1e6
