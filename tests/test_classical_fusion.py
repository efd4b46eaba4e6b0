"""Classical RGB-NIR fusions: hand-computed pixels, identity inputs, value range, batching, jit, validation."""

import functools

import jax
import numpy as np
import pytest

from rgbnir_jax.fusion import classical
from rgbnir_jax.fusion.classical import (CLASSICAL_FUSIONS, bayesian_fusion, channel_sum, high_pass_fusion,
                                         hsv_fusion, rgb_to_ycbcr, ycbcr_fusion)

RNG = np.random.default_rng(0)


def run(fn, *args, **kwargs):
    """Evaluate under jit (one compilation instead of many eager dispatches; the functions are jit-able)."""
    return np.asarray(jax.jit(functools.partial(fn, **kwargs))(*args))


RGB = RNG.uniform(0, 255, (2, 24, 20, 3)).astype(np.float32)
NIR = RNG.uniform(0, 255, (2, 24, 20)).astype(np.float32)


def _luma(rgb):
    return np.asarray(rgb_to_ycbcr(rgb / 255.0))[..., 0] * 255.0


def test_hsv_fusion_by_hand():
    rgb = np.array([[[[200.0, 100.0, 50.0]]]])
    nir = np.array([[[100.0]]])
    # V = 200 -> 0.5 * 200 + 0.5 * 100 = 150: same hue and saturation, every channel scaled by 150 / 200.
    np.testing.assert_allclose(run(hsv_fusion, rgb, nir), [[[[150, 75, 37.5]]]], atol=1e-3)
    np.testing.assert_allclose(run(hsv_fusion, rgb, nir, weight=1.0), [[[[100, 50, 25]]]], atol=1e-3)


def test_channel_sum_by_hand():
    rgb = np.array([[[[200, 100, 50]]]], np.uint8)
    np.testing.assert_allclose(run(channel_sum, rgb, np.array([[[100]]], np.uint8)), [[[[255, 200, 150]]]])


def test_ycbcr_fusion_by_hand():
    rgb = np.array([[[[200.0, 100.0, 50.0]]]])
    y = 0.299 * 200 + 0.587 * 100 + 0.114 * 50
    out = run(ycbcr_fusion, rgb, np.array([[[y + 40.0]]]))
    # Y moves by 0.5 * 40 = 20 with the chroma kept: every channel moves by 20.
    np.testing.assert_allclose(out, rgb + 20.0, atol=1e-3)


def test_identity_inputs_give_back_the_rgb_image():
    v = RGB.max(-1)
    np.testing.assert_allclose(run(hsv_fusion, RGB, v), RGB, atol=2e-3)
    np.testing.assert_allclose(run(ycbcr_fusion, RGB, _luma(RGB)), RGB, atol=2e-3)
    np.testing.assert_allclose(run(hsv_fusion, RGB, NIR, weight=0.0), RGB, atol=2e-3)
    flat = np.full(NIR.shape, 90.0, np.float32)  # no NIR detail: nothing to transfer
    np.testing.assert_allclose(run(high_pass_fusion, RGB, flat), RGB, atol=2e-3)
    np.testing.assert_allclose(run(bayesian_fusion, RGB, _luma(RGB)), RGB, atol=2e-2)


def test_grey_images_follow_the_nir_where_they_should():
    grey = np.repeat(RNG.uniform(0, 255, (1, 8, 8, 1)), 3, -1).astype(np.float32)
    nir = RNG.uniform(0, 255, (1, 8, 8)).astype(np.float32)
    np.testing.assert_allclose(run(ycbcr_fusion, grey, nir, weight=1.0)[..., 0], nir, atol=2e-3)
    np.testing.assert_allclose(run(bayesian_fusion, grey, nir, lam=0.0)[..., 1], nir, atol=2e-3)


def test_high_pass_fusion_adds_nir_detail():
    rgb = np.full((1, 32, 32, 3), 120.0, np.float32)
    nir = np.full((1, 32, 32), 100.0, np.float32)
    nir[:, :, 16:] = 160.0  # an NIR edge the visible image lacks
    out = run(high_pass_fusion, rgb, nir)[0, 16, :, 0]
    assert out[17] > 125 and out[14] < 115  # detail on both sides of the edge
    assert abs(out[0] - 120) < 0.5 and abs(out[-1] - 120) < 0.5  # far from it nothing changes


def test_bayesian_fusion_keeps_visible_structure_and_nir_level():
    rgb = np.zeros((1, 16, 16, 3), np.float32)
    rgb[:, 4:12, 4:12] = 100.0  # a visible square on black
    nir = np.full((1, 16, 16), 150.0, np.float32)
    out = run(bayesian_fusion, rgb, nir, lam=4.0)[0, ..., 0]
    assert out[8, 8] - out[0, 0] > 50  # the visible edge survives (TV prefers a flat offset x)
    assert 60 < out.mean() < 200  # pulled towards the NIR level from the visible mean of 25


@pytest.mark.parametrize("name", sorted(CLASSICAL_FUSIONS))
def test_range_batching_and_jit(name):
    fn = CLASSICAL_FUSIONS[name]
    kwargs = {"em_iters": 2, "tv_iters": 20} if name == "bayesian" else {}
    out = run(fn, RGB.astype(np.uint8), NIR.astype(np.uint8), **kwargs)
    assert out.shape == RGB.shape and out.dtype == np.float32
    assert out.min() >= 0 and out.max() <= 255
    assert np.abs(out - RGB.astype(np.uint8)).max() > 1  # the NIR image did change something
    single = run(fn, RGB[1:].astype(np.uint8), NIR[1:, ..., None].astype(np.uint8), **kwargs)
    np.testing.assert_allclose(out[1:], single, atol=1e-3)


def test_validation_names_the_argument():
    with pytest.raises(ValueError, match="rgb"):
        hsv_fusion(RGB[..., :2], NIR)
    with pytest.raises(ValueError, match="nir"):
        channel_sum(RGB, NIR[:, :10])
    with pytest.raises(ValueError, match="rgb.*0..255"):
        ycbcr_fusion(RGB * 2, NIR)
    with pytest.raises(ValueError, match="weight"):
        hsv_fusion(RGB, NIR, weight=1.5)
    with pytest.raises(ValueError, match="size"):
        high_pass_fusion(RGB, NIR, size=18)
    assert classical.gaussian_kernel1d(19, 3.0).sum() == pytest.approx(1.0)
