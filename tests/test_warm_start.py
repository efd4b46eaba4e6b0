"""Warm start (`init=`): the refinement starts from a given disparity, padded and brought to feature resolution.

Small configurations keep compilation short (2 cores).  The exact checks zero the flow head, so that no update
moves the match: whatever the other weights, every prediction is then the initial disparity upsampled.
"""

import jax
import numpy as np
import pytest

import rgbnir_jax
from benchmarks.warm_start import camera_pan_sequence
from rgbnir_jax.models.padding import pad_amounts
from rgbnir_jax.models.refinement import flow_init_from_disparity

SMALL = rgbnir_jax.RAFTStereoConfig(hidden_dims=(32, 32, 32), n_downsample=3, n_gru_layers=2, valid_iters=2)
SMALL_FF = rgbnir_jax.FeatureFusionConfig(hidden_dims=(32, 32, 32), n_downsample=3, n_gru_layers=1,
                                          corr_levels=2, valid_iters=2)


def _zero_flow_head(variables):
    """The same variables with `update_block.flow_head.conv2` zeroed: every update's delta flow is 0."""
    params = jax.tree_util.tree_map(lambda x: x, variables["params"])
    head = dict(params["update_block"]["flow_head"])
    head["conv2"] = jax.tree_util.tree_map(np.zeros_like, head["conv2"])
    params["update_block"] = {**params["update_block"], "flow_head": head}
    return {**variables, "params": params}


@pytest.fixture(scope="module")
def model():
    return rgbnir_jax.load_stereo_model(None, SMALL, seed=1)


@pytest.fixture(scope="module")
def frozen(model):
    return rgbnir_jax.StereoModel(SMALL, _zero_flow_head(model.variables))


def shifted_pair(h=64, w=96, shift=8, seed=0):
    """A random texture and the same texture moved `shift` px left: true disparity `shift` everywhere."""
    rng = np.random.default_rng(seed)
    wide = rng.integers(0, 256, (1, h, w + shift, 3)).astype(np.uint8)
    return wide[:, :, shift:], wide[:, :, :w]


def test_flow_init_is_the_block_mean_over_the_factor_negated():
    disparity = np.arange(2 * 8 * 12, dtype=np.float32).reshape(2, 8, 12)
    flow = np.asarray(flow_init_from_disparity(disparity, 4))
    assert flow.shape == (2, 2, 3)
    np.testing.assert_allclose(flow[1, 0, 2], -disparity[1, 0:4, 8:12].mean() / 4, rtol=1e-6)
    np.testing.assert_allclose(flow_init_from_disparity(np.full((1, 16, 16), 6.0), 8), -0.75)
    with pytest.raises(ValueError, match="disparity"):
        flow_init_from_disparity(np.zeros((1, 10, 16)), 4)


def _interior(maps, h, w, factor):
    """The pixels of (..., h, w) cropped maps whose feature pixel is not on the padded frame's border.

    The convex upsampling (like the reference's `F.unfold(padding=1)`) reads zero flow outside the frame, so
    the outermost ring of feature pixels is pulled toward 0 whatever the flow.
    """
    (top, bottom), (left, right) = pad_amounts(h, w)
    rows = np.arange(h) + top
    cols = np.arange(w) + left
    keep_r = (rows >= factor) & (rows < h + top + bottom - factor)
    keep_c = (cols >= factor) & (cols < w + left + right - factor)
    return maps[..., keep_r, :][..., keep_c]


def test_without_updates_every_prediction_is_the_init(frozen):
    # 50 x 75 is padded to 64 x 96: a constant init survives the edge padding, the block mean and the
    # convex upsampling exactly, so whatever the encoders and GRUs compute the answer is the init
    left, right = shifted_pair(50, 75, shift=5)
    warm = np.asarray(frozen.predictions(left, right, 3, init=np.full((1, 50, 75), 5.0)))
    cold = np.asarray(frozen.predictions(left, right, 3))
    assert warm.shape == (3, 1, 50, 75)
    np.testing.assert_allclose(_interior(warm, 50, 75, 8), 5.0, atol=1e-4)
    assert np.all((warm > 0) & (warm <= 5.0 + 1e-4))  # the border ring: a convex mix of 5 and the zero outside
    np.testing.assert_allclose(cold, 0.0, atol=1e-6)
    np.testing.assert_allclose(frozen.disparity(left[0], right[0], 3, init=np.full((50, 75), 5.0)), warm[-1],
                               atol=1e-5)


def test_init_is_padded_like_the_images(model):
    left, right = shifted_pair(50, 75, shift=3)
    init = np.random.default_rng(1).uniform(0, 6, (1, 50, 75)).astype(np.float32)
    (top, bottom), (lft, rgt) = pad_amounts(50, 75)
    pad = lambda x: np.pad(x, ((0, 0), (top, bottom), (lft, rgt)) + ((0, 0),) * (x.ndim - 3), mode="edge")
    padded = np.asarray(model.predictions(pad(left), pad(right), 2, init=pad(init)))
    np.testing.assert_allclose(model.predictions(left, right, 2, init=init),
                               padded[..., top:top + 50, lft:lft + 75], atol=1e-4)


def test_a_known_shift_is_recovered_sooner_from_the_init(model):
    left, right = shifted_pair(shift=8)
    cold = np.asarray(model.predictions(left, right, 3))
    warm = np.asarray(model.predictions(left, right, 3, init=np.full((1, 64, 96), 8.0)))
    error = lambda p: np.abs(p - 8.0).mean(axis=(1, 2, 3))
    assert np.all(error(warm) < error(cold)), (error(warm), error(cold))
    # starting from the cold start's own answer, the first iteration is already nearer that answer (a raw
    # answer can be negative where matching failed; init must not be, so it is clipped as the README says)
    final = np.maximum(cold[-1], 0)
    again = np.asarray(model.predictions(left, right, 3, init=final))
    assert np.abs(again[0] - final).mean() < np.abs(cold[0] - final).mean()


def test_feature_fusion_warm_start():
    ff = rgbnir_jax.load_feature_fusion_model(None, SMALL_FF, seed=2)
    frozen = rgbnir_jax.FeatureFusionModel(SMALL_FF, _zero_flow_head(ff.variables))
    rgb_l, rgb_r = shifted_pair(64, 64, shift=4)
    nir_l, nir_r = rgb_l[..., :1], rgb_r[..., :1]
    every = np.asarray(frozen.predictions(rgb_l, rgb_r, nir_l, nir_r, 2, init=np.full((1, 64, 64), 4.0)))
    assert every.shape == (4, 1, 64, 64)  # 2 iterations x the schedule (fusion, nir)
    np.testing.assert_allclose(_interior(every, 64, 64, 8), 4.0, atol=1e-4)
    cold = np.asarray(ff.disparity(rgb_l, rgb_r, nir_l, nir_r, 2))
    warm = np.asarray(ff.disparity(rgb_l, rgb_r, nir_l, nir_r, 2, init=np.full((1, 64, 64), 4.0)))
    assert np.abs(warm - 4.0).mean() < np.abs(cold - 4.0).mean()


def test_bad_init_is_refused_naming_it(model):
    left, right = shifted_pair()
    for bad in (np.zeros((1, 64, 95)), np.zeros((2, 64, 96)), np.full((1, 64, 96), np.nan), "zero",
                np.zeros((1, 64, 96), bool), np.full((1, 64, 96), -50.0)):
        with pytest.raises(ValueError, match="init"):
            model.disparity(left, right, 2, init=bad)


def test_the_measured_sequence_pans_the_camera():
    frames = camera_pan_sequence(3, 40, 64, shift=2, seed=5)
    assert len(frames) == 3
    for left, right, gt in frames:
        assert left.shape == right.shape == (1, 40, 64, 3) and left.dtype == np.uint8 and gt.shape == (1, 40, 64)
        assert np.all(gt > 0)
    (l0, _, d0), (l1, _, d1) = frames[:2]
    np.testing.assert_array_equal(l1[:, :, :-2], l0[:, :, 2:])  # the view moved 2 px: the content 2 px left
    np.testing.assert_array_equal(d1[:, :, :-2], d0[:, :, 2:])
