"""Photometric differences between the views: the world-like scenes' camera differences (`camera_differences`)
and the training option `data.color_augment` (`StereoColorJitter`, RAFT-Stereo's colour jitter with random
grayscale and channel gains)."""

import numpy as np
import pytest

from acquisition.synthetic import camera_differences
from acquisition.synthetic.camera_pair import BLUR_PX, GAIN, GAMMA, NOISE_DN, WHITE_BALANCE, gaussian_blur
from rgbnir_jax.data.color_augment import StereoColorJitter
from rgbnir_jax.data.pipeline import make_pipeline
from rgbnir_jax.training.config import base_config, validate
from rgbnir_jax.training.data import ProceduralSource, pipeline_options
from rgbnir_jax.training.describe import describe_pipeline


def test_camera_differences_follow_their_formula_and_differ_between_views():
    grey = {"rgb_left": np.full((64, 64, 3), 128, np.uint8), "rgb_right": np.full((64, 64, 3), 128, np.uint8),
            "nir_left": np.full((64, 64, 1), 90, np.uint8), "nir_right": np.full((64, 64, 1), 90, np.uint8),
            "frame_id": "x"}
    out, drawn = camera_differences(np.random.default_rng(3), grey)
    assert out["frame_id"] == "x"
    for key in ("rgb_left", "rgb_right", "nir_left", "nir_right"):
        p = drawn[key]
        assert GAIN[0] <= p["gain"] <= GAIN[1] and GAMMA[0] <= p["gamma"] <= GAMMA[1]
        assert BLUR_PX[0] <= p["blur"] <= BLUR_PX[1] and NOISE_DN[0] <= p["noise"] <= NOISE_DN[1]
        balance = p.get("white_balance", np.ones(1))
        assert np.all((WHITE_BALANCE[0] <= balance) & (balance <= WHITE_BALANCE[1]))
        # a flat image stays flat under the blur: 255 (v / 255) ** gamma * gain * balance, plus zero-mean noise
        expected = 255 * (grey[key][0, 0] / 255.0) ** p["gamma"] * p["gain"] * balance
        np.testing.assert_allclose(out[key].reshape(-1, out[key].shape[-1]).mean(axis=0), expected, atol=0.6)
        assert out[key].dtype == np.uint8 and out[key].shape == grey[key].shape
    assert drawn["rgb_left"]["blur"] == drawn["nir_left"]["blur"] != drawn["rgb_right"]["blur"]  # one lens a view
    assert abs(out["rgb_left"].mean() - out["rgb_right"].mean()) > 1.0
    with pytest.raises(ValueError, match="rgb_left"):
        camera_differences(np.random.default_rng(0), {"rgb_left": np.zeros((4, 4, 3), np.float32)})


def test_the_blur_is_a_unit_gaussian_of_its_sigma():
    impulse = np.zeros((41, 41, 1))
    impulse[20, 20] = 1.0
    for sigma in (1.5, 3.0):
        out = gaussian_blur(impulse, sigma)[..., 0]
        assert out.sum() == pytest.approx(1.0, abs=1e-9)
        offsets = np.arange(41) - 20
        assert (out.sum(axis=0) * offsets ** 2).sum() == pytest.approx(sigma ** 2, rel=0.03)
    # sigma 0.5: taps exp(-k^2 / 0.5) for k = -2..2, normalised; the centre keeps their centre weight squared
    taps = np.exp(-np.arange(-2, 3) ** 2 / 0.5)
    assert gaussian_blur(impulse, 0.5)[20, 20, 0] == pytest.approx((1 / taps.sum()) ** 2, rel=1e-9)
    np.testing.assert_array_equal(gaussian_blur(impulse, 0.0), impulse)


def test_world_like_training_views_differ_photometrically_planar_ones_do_not():
    def ratios(style):
        source = ProceduralSource(6, 48, 64, seed=2, render=False, style=style)
        items = [source.at_epoch(i, 0) for i in range(6)]
        return [(item["rgb_left"].mean() / item["rgb_left_clean"].mean(),
                 item["rgb_right"].mean() / item["rgb_right_clean"].mean()) for item in items], items

    planar, items = ratios("planar")
    assert all(left == right == 1.0 for left, right in planar)
    assert all(np.array_equal(item["rgb_right"], item["rgb_right_clean"]) for item in items)
    world, _ = ratios("world")
    assert sum(abs(np.log(left / right)) > 0.01 for left, right in world) >= 4


def _pair(value=(200, 60, 30)):
    image = np.zeros((8, 8, 3), np.uint8) + np.array(value, np.uint8)
    return {"rgb_left": image, "rgb_right": image.copy(), "nir_left": np.full((8, 8, 1), 7, np.uint8),
            "nir_right": np.full((8, 8, 1), 9, np.uint8), "disparity": np.full((8, 8), 3.5, np.float32)}


def test_stereo_color_jitter_one_draw_per_pair_or_per_view():
    for seed in range(5):
        same = StereoColorJitter(asymmetric_p=0.0)(_pair(), np.random.default_rng(seed))
        np.testing.assert_array_equal(same["rgb_left"], same["rgb_right"])
        np.testing.assert_array_equal(same["nir_right"], _pair()["nir_right"])
        np.testing.assert_array_equal(same["disparity"], _pair()["disparity"])
    apart = [StereoColorJitter(asymmetric_p=1.0)(_pair(), np.random.default_rng(s)) for s in range(5)]
    assert all(not np.array_equal(a["rgb_left"], a["rgb_right"]) for a in apart)
    grey = StereoColorJitter(grayscale_p=1.0)(_pair(), np.random.default_rng(0))
    for side in ("left", "right"):
        rgb = grey[f"rgb_{side}"].astype(int)
        assert np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 1], rgb[..., 2])


def test_stereo_color_jitter_operations_by_hand():
    neutral = {"order": np.arange(4), "brightness": 1.0, "contrast": 1.0, "saturation": 1.0, "hue": 0.0,
               "gains": np.ones(3)}
    pixel = np.array([[[200, 60, 30]]], np.uint8)
    apply = StereoColorJitter.apply
    np.testing.assert_array_equal(apply(pixel, neutral, False), pixel)
    assert apply(pixel, {**neutral, "brightness": 1.2}, False).tolist() == [[[240, 72, 36]]]
    grey = 0.299 * 200 + 0.587 * 60 + 0.114 * 30  # 98.6
    assert apply(pixel, {**neutral, "saturation": 0.0}, False).tolist() == [[[round(grey)] * 3]]
    assert apply(pixel, {**neutral, "contrast": 0.5}, False).tolist() == [[[round(0.5 * v + 0.5 * grey)
                                                                            for v in (200, 60, 30)]]]
    red = np.array([[[255, 0, 0]]], np.uint8)
    assert apply(red, {**neutral, "hue": 1 / 3}, False).tolist() == [[[0, 255, 0]]]  # a third of a turn
    assert apply(pixel, {**neutral, "gains": np.array([1.1, 1.0, 0.9])}, False).tolist() == [[[220, 60, 27]]]
    draw = StereoColorJitter().draw(np.random.default_rng(0))
    assert 0.6 <= draw["brightness"] <= 1.4 and 0.6 <= draw["contrast"] <= 1.4 and 0 <= draw["saturation"] <= 1.4
    assert abs(draw["hue"]) <= 0.5 / 3.14 and np.all(np.abs(draw["gains"] - 1) <= 0.1)


def test_the_config_switches_reach_the_pipeline():
    c = base_config("raft_stereo")
    assert c.data.train.style == "planar" and not c.data.color_augment
    c.data.color_augment = True
    c.data.train.style = "world"
    validate(c, check_paths=False)
    assert pipeline_options(c.data)["color_augment"] is True
    steps = describe_pipeline(c.data)
    assert "world-like" in steps[0] and any("RGB colour jitter" in s for s in steps)
    c.data.train.style = "forest"
    with pytest.raises(ValueError, match=r"config.data.train.style must be one of \('planar', 'world'\)"):
        validate(c, check_paths=False)
    source = ProceduralSource(4, 32, 48, seed=0, render=False)
    batches = [next(iter(make_pipeline(source, batch_size=2, crop=(32, 48), seed=1, augment=False,
                                       color_augment=on))) for on in (False, True)]
    for key in ("nir_left", "nir_right", "disparity"):
        np.testing.assert_array_equal(batches[0][key], batches[1][key])
    assert not np.array_equal(batches[0]["rgb_left"], batches[1]["rgb_left"])
