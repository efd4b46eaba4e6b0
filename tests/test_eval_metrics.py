"""Evaluation metrics against values worked out by hand, and the SGBM matcher on a known shift."""

import math

import numpy as np
import pytest

from rgbnir_jax.evaluation import metrics
from rgbnir_jax.evaluation.methods import _fill_invalid, select_methods, sgbm_disparity

NAN = float("nan")


def test_disparity_metrics_by_hand():
    pred = np.array([[1.0, 2.0], [3.0, 8.0]])
    gt = np.array([[1.5, 2.0], [NAN, 4.0]])  # errors 0.5, 0, (unknown), 4
    m = metrics.disparity_metrics(pred, gt)
    assert m["disp_mae"] == pytest.approx(4.5 / 3)
    assert m["disp_rmse"] == pytest.approx(math.sqrt((0.25 + 16.0) / 3))
    assert (m["disp_lt1"], m["disp_lt3"], m["disp_lt5"]) == pytest.approx((2 / 3, 2 / 3, 1.0))
    valid = np.array([[False, True], [True, True]])  # drops the 0.5 px pixel
    m = metrics.disparity_metrics(pred, gt, valid)
    assert m["disp_mae"] == pytest.approx(2.0)
    assert m["disp_rmse"] == pytest.approx(math.sqrt(8.0))
    assert m["disp_lt1"] == pytest.approx(0.5)
    assert metrics.disparity_stats(pred, gt, max_disparity=3.0)["n"] == 2  # gt 4 px left out


def test_depth_metrics_by_hand():
    fx, baseline = 100.0, 0.5  # fx * B = 50 px m
    pred = np.array([[10.0, 10.0, 1.0], [7.0, 1.0, 4.5]])
    uvd = np.array([
        [0, 0, 10.0],   # z* = 5, z = 5: error 0
        [2, 1, 5.0],    # z* = 10, z = 50 / 4.5 = 11.11: error 10/9, ratio 1.11
        [1, 0, 20.0],   # z* = 2.5, z = 5: error 2.5, ratio 2
        [0, 1, 10.0],   # z* = 5, z = 50 / 7: error 15/7, ratio 1.43
        [5, 0, 10.0],   # outside the image: dropped
        [1, 1, 0.0],    # no disparity: dropped
    ])
    errors = np.array([0.0, 10 / 9, 2.5, 15 / 7])
    m = metrics.depth_metrics(pred, uvd, fx, baseline)
    assert m["depth_mae"] == pytest.approx(errors.mean())
    assert m["depth_rmse"] == pytest.approx(math.sqrt(np.mean(errors ** 2)))
    assert (m["delta1"], m["delta2"], m["delta3"]) == pytest.approx((0.5, 0.75, 0.75))
    assert metrics.depth_stats(pred, uvd, fx, baseline)["n"] == 4
    assert metrics.depth_stats(pred, uvd, fx, baseline, max_depth_m=6.0)["n"] == 3


def test_depth_failed_prediction_is_penalised_not_dropped():
    m = metrics.depth_metrics(np.zeros((2, 2)), np.array([[0, 0, 10.0]]), 100.0, 0.5)
    assert m["delta3"] == 0.0 and m["depth_mae"] > 1e3


def test_pooling_equals_metrics_of_all_pixels():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(1, 20, (2, 5, 7)), rng.uniform(1, 20, (2, 3, 7))
    pooled = metrics.finish_disparity(metrics.pool_stats(
        [metrics.disparity_stats(a[0], a[1]), metrics.disparity_stats(b[0], b[1])]))
    joint = metrics.disparity_metrics(np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]]))
    assert pooled == pytest.approx(joint)
    assert math.isnan(metrics.finish_depth(metrics.pool_stats([]))["depth_rmse"])


def test_bad_arguments_name_themselves():
    with pytest.raises(ValueError, match="pred and gt"):
        metrics.disparity_metrics(np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="valid"):
        metrics.disparity_metrics(np.zeros((2, 2)), np.ones((2, 2)), valid=np.ones((3, 2), bool))
    with pytest.raises(ValueError, match="lidar_uvd"):
        metrics.depth_metrics(np.zeros((2, 2)), np.zeros((4, 2)), 100.0, 0.5)
    with pytest.raises(ValueError, match="fx"):
        metrics.depth_metrics(np.zeros((2, 2)), np.zeros((4, 3)), 0.0, 0.5)
    with pytest.raises(ValueError, match="methods"):
        select_methods("no-such-method")


def test_select_methods_patterns_keep_registry_order():
    names = [m.name for m in select_methods("sgbm-nir, sgbm-rgb")]
    assert names == ["sgbm-rgb", "sgbm-nir"]
    assert len(select_methods("sgbm-*")) == 7


def test_fill_invalid_takes_the_farther_neighbour():
    disp = np.array([[5.0, 0.0, 3.0, 0.0]], np.float32)
    valid = disp > 0
    assert _fill_invalid(disp, valid).tolist() == [[5.0, 3.0, 3.0, 3.0]]


def test_sgbm_recovers_a_known_shift():
    rng = np.random.default_rng(1)
    texture = rng.integers(0, 256, (64, 120, 3)).astype(np.uint8)
    texture = np.repeat(np.repeat(texture, 2, 0), 2, 1)[:64, :120]
    shift = 7
    left, right = texture[:, :-shift], texture[:, shift:]  # left(x) = right(x - 7)
    disp, density = sgbm_disparity(left, right, 16)
    assert density > 0.5
    assert np.median(np.abs(disp[:, 20:-20] - shift)) < 0.5
