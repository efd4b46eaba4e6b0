"""End to end: the sample generator and the SceneFlow render command write what open_dataset reads."""

from __future__ import annotations

import numpy as np
from conftest import cropped_sceneflow

from rgbnir_jax.data import open_dataset, read_pfm
from rgbnir_jax.data.sample import write_sample


def test_sample_generator_round_trip(tmp_path):
    write_sample(tmp_path / "sample", frames=2, size=(64, 96), progress=False)
    ds = open_dataset(tmp_path / "sample")
    item = ds[1]
    assert len(ds) == 2 and item["condition"] == "night"
    assert item["nir_left"].shape == (64, 96, 1) and item["source"] == "synthetic"
    # synthetic LiDAR points project back onto the true disparity
    uvd = item["lidar_uvd"]
    assert len(uvd) > 100
    u, v = np.round(uvd[:, 0]).astype(int), np.round(uvd[:, 1]).astype(int)
    assert np.median(np.abs(item["disparity"][v, u] - uvd[:, 2])) < 0.05


def test_render_command_on_cropped_sceneflow(tmp_path):
    from acquisition.__main__ import main

    scene = cropped_sceneflow(tmp_path)
    assert main(["render", "--sceneflow", str(tmp_path / "sf"), "--out", str(tmp_path / "out"),
                 "--lighting", "indoor", "--seed", "1", "--exposure", "auto"]) == 0
    ds = open_dataset(tmp_path / "out")
    item = ds[0]
    assert item["condition"] == "indoor" and item["frame_id"] == "0006"
    np.testing.assert_array_equal(item["disparity"], read_pfm(scene / "disparity" / "0006.pfm"))
    assert item["calibration"]["fx"] == 1050.0 and item["nir_right"].shape == (64, 96, 1)
    assert "lighting_json" in item["attrs"]
    assert item["attrs"]["exposure_mode"] == "auto" and item["attrs"]["albedo"] == "material"


def test_render_command_renders_each_frame_several_times_at_fixed_exposure(tmp_path):
    import json

    from acquisition.__main__ import main
    from acquisition.synthetic import FIXED_EXPOSURE

    scene = cropped_sceneflow(tmp_path)
    assert main(["render", "--sceneflow", str(tmp_path / "sf"), "--out", str(tmp_path / "out"),
                 "--lighting", "night", "--renders-per-frame", "3"]) == 0
    ds = open_dataset(tmp_path / "out")
    items = sorted((ds[i] for i in range(len(ds))), key=lambda it: it["frame_id"])
    assert [it["frame_id"] for it in items] == ["0006_0", "0006_1", "0006_2"]  # one folder per render
    disparity = read_pfm(scene / "disparity" / "0006.pfm")
    lo, hi = FIXED_EXPOSURE["night"]["rgb"]
    for k, item in enumerate(items):
        np.testing.assert_array_equal(item["disparity"], disparity)
        assert item["attrs"]["render_index"] == k and item["attrs"]["exposure_mode"] == "fixed"
        lighting = json.loads(item["attrs"]["lighting_json"])
        # the exposure stored with the images is the fixed one of the render's lighting, the same for both views
        assert lo <= item["exposure"]["rgb_exposure_left"] <= hi
        assert item["exposure"]["rgb_exposure_left"] == item["exposure"]["rgb_exposure_right"]
        assert np.isclose(item["exposure"]["rgb_exposure_left"], lighting["exposure_rgb"])
        assert np.isclose(item["exposure"]["nir_gain"], lighting["gain_nir"])
    # three independent lightings of the same frame
    assert len({round(float(it["exposure"]["rgb_exposure_left"]), 6) for it in items}) == 3
    assert not np.array_equal(items[0]["nir_left"], items[1]["nir_left"])


def test_render_rejects_bad_options(tmp_path):
    import pytest

    from acquisition.render import render_sceneflow

    cropped_sceneflow(tmp_path)
    for option, value in (("renders_per_frame", 0), ("exposure", "manual"), ("albedo", "texture")):
        with pytest.raises(ValueError, match=option):
            render_sceneflow(str(tmp_path / "sf"), str(tmp_path / "out"), progress=False, **{option: value})


def test_sceneflow_dataset_renders_each_frame_several_times(tmp_path):
    from rgbnir_jax.data.sceneflow import SceneFlowDataset

    cropped_sceneflow(tmp_path)
    ds = SceneFlowDataset(tmp_path / "sf", lighting="day", renders_per_frame=2)
    assert len(ds) == 2
    a, b = ds[0], ds[1]
    assert (a["frame_id"], b["frame_id"]) == ("FlyingThings3D/0006_0", "FlyingThings3D/0006_1")
    np.testing.assert_array_equal(a["disparity"], b["disparity"])
    assert a["exposure"]["exposure_rgb"] != b["exposure"]["exposure_rgb"]  # fixed, drawn per render
    np.testing.assert_array_equal(ds[1]["rgb_left"], b["rgb_left"])  # deterministic
