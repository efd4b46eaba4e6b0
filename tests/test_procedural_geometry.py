"""Procedural scenes with the released rig's geometry (issue 27): focal length, baseline and depths in metres,
and the default evaluation sequence built on them."""

import numpy as np
import pytest

from acquisition.synthetic import procedural_scene
from acquisition.synthetic.procedural import scene_layers
from rgbnir_jax.contract import (RIG_BACKGROUND_DEPTH_M, RIG_BASELINE_M, RIG_FOCAL_PER_WIDTH, RIG_OBJECT_DEPTH_M)
from rgbnir_jax.evaluation.sequence import DEFAULT_SIZE, ProceduralSequence


@pytest.mark.parametrize("seed", range(6))
def test_rig_layers_sit_at_their_drawn_depths(seed):
    h, w = 60, 80
    layers, K, baseline = scene_layers(seed, h, w, geometry="rig")
    fb = K[0, 0] * baseline
    assert K[0, 0] == pytest.approx(RIG_FOCAL_PER_WIDTH * w) and baseline == RIG_BASELINE_M
    bg = layers[0]
    z_centre = fb / (bg["a"] + bg["b"] * (w - 1) / 2 + bg["c"] * (h - 1) / 2)
    assert RIG_BACKGROUND_DEPTH_M[0] <= z_centre <= RIG_BACKGROUND_DEPTH_M[1]
    depths = [fb / (L["a"] + L["b"] * L["cx"] + L["c"] * L["cy"]) for L in layers[1:]]
    assert all(RIG_OBJECT_DEPTH_M[0] <= z <= min(RIG_OBJECT_DEPTH_M[1], 0.8 * z_centre) + 1e-9 for z in depths)
    assert depths == sorted(depths, reverse=True)  # back to front: the z-buffer's order


def test_rig_scene_disparity_is_positive_and_scales_with_the_width():
    small, large = (procedural_scene(3, 60, 80, geometry="rig"), procedural_scene(3, 120, 160, geometry="rig"))
    assert small["baseline"] == large["baseline"] == RIG_BASELINE_M
    for scene in (small, large):
        assert np.all(scene["disparity_left"] > 0) and np.all(scene["disparity_right"] > 0)
    # the same draws at twice the size: the background's disparity at the centre doubles (f grows with W)
    centre = lambda s: s["disparity_left"][s["disparity_left"].shape[0] // 2, 1]  # noqa: E731
    assert centre(large) == pytest.approx(2 * centre(small), rel=0.05)


def test_toy_geometry_is_unchanged():
    scene = procedural_scene(0, 48, 64)
    assert scene["baseline"] == 0.1 and scene["K"][0, 0] == 64.0
    layers, _, _ = scene_layers(0, 48, 64)
    assert 2.0 * 64 / 96 <= layers[0]["a"] <= 4.0 * 64 / 96  # the background's 2-4 px per 96 columns


def test_unknown_geometry_is_named():
    with pytest.raises(ValueError, match="geometry"):
        procedural_scene(0, 32, 32, geometry="lab")
    with pytest.raises(ValueError, match="geometry"):
        ProceduralSequence(1, (32, 32), geometry="lab")


def test_default_sequence_uses_the_rig():
    seq = ProceduralSequence(1, conditions=("night",), lidar_points=10)
    assert seq.size == DEFAULT_SIZE == (240, 320)
    calibration = ProceduralSequence(1, (48, 64), conditions=("night",), lidar_points=10)[0]["calibration"]
    assert calibration["fx"] == pytest.approx(RIG_FOCAL_PER_WIDTH * 64)
    assert calibration["baseline_m"] == RIG_BASELINE_M
    assert "48x64 px, the rig's geometry, seed 0" in ProceduralSequence(1, (48, 64)).describe()
    # the toy geometry's line is the one the sequence had before, so earlier results are recognised as its own
    assert ProceduralSequence(1, (48, 64), geometry="toy").describe().endswith("48x64 px, seed 0")
