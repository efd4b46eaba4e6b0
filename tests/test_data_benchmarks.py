"""Middlebury 2014, ETH3D two-view and KITTI 2012/2015 readers on folders built with each format's conventions."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rgbnir_jax.data import DataError, detect_format, open_dataset, write_pfm, write_png


def _images(h=24, w=40, seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8), rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def _middlebury_scene(folder, *, eth3d=False):
    left, right = _images()
    write_png(folder / "im0.png", left)
    write_png(folder / "im1.png", right)
    disp = np.full((24, 40), 7.5, np.float32)
    disp[0, 0] = np.inf  # unknown
    write_pfm(folder / "disp0GT.pfm", disp)
    mask = np.full((24, 40), 255, np.uint8)
    mask[:, :4] = 128  # occluded
    cv2.imwrite(str(folder / "mask0nocc.png"), mask)
    cx1, doffs = (20.25, 0) if eth3d else (23.75, 3.5)  # ETH3D's rectified pairs share one principal point
    (folder / "calib.txt").write_text(  # both benchmarks' files have the same keys
        f"cam0=[1000.5 0 20.25; 0 1000.5 12; 0 0 1]\ncam1=[1000.5 0 {cx1}; 0 1000.5 12; 0 0 1]\n"
        f"doffs={doffs}\nbaseline=193.001\nwidth=40\nheight=24\nndisp=64\nisint=0\nvmin=2\nvmax=60\n"
        "dyavg=0.3\ndymax=0.9\n")
    return left, right


@pytest.mark.parametrize("eth3d", [False, True])
def test_middlebury_format(tmp_path, eth3d):
    left, right = _middlebury_scene(tmp_path / "scene1", eth3d=eth3d)
    assert detect_format(tmp_path) == "middlebury"
    ds = open_dataset(tmp_path)
    item = ds[0]
    np.testing.assert_array_equal(item["rgb_left"], left)
    np.testing.assert_array_equal(item["rgb_right"], right)
    assert "nir_left" not in item and item["benchmark"] == ("eth3d" if eth3d else "middlebury")
    assert np.isnan(item["disparity"][0, 0]) and item["disparity"][5, 5] == 7.5
    assert not item["mask_nocc"][:, :4].any() and item["mask_nocc"][:, 4:].all()
    calib = item["calibration"]
    assert calib["fx"] == 1000.5 and calib["doffs"] == (0 if eth3d else 3.5)
    assert calib["baseline_m"] == pytest.approx(0.193001) and calib["ndisp"] == 64


def test_middlebury_and_eth3d_are_told_apart_by_path_then_doffs(tmp_path):
    _middlebury_scene(tmp_path / "ETH3D" / "two_view_training" / "s1")  # doffs 3.5, but the path says ETH3D
    _middlebury_scene(tmp_path / "x" / "delivery_area_1l")
    _middlebury_scene(tmp_path / "MiddEval3" / "trainingQ" / "s2", eth3d=True)  # doffs 0, the path says Middlebury
    names = {i["frame_id"]: i["benchmark"] for i in open_dataset(tmp_path)}
    assert names == {"s1": "eth3d", "delivery_area_1l": "eth3d", "s2": "middlebury"}
    assert open_dataset(tmp_path).benchmark is None  # mixed
    forced = open_dataset(tmp_path / "MiddEval3", format="eth3d")
    assert forced.benchmark == "eth3d" and forced[0]["benchmark"] == "eth3d"


@pytest.mark.parametrize("layout", ["kitti2015", "kitti2012"])
def test_kitti_formats(tmp_path, layout):
    left_dir, right_dir, disp_dir, calib_dir, keys = {
        "kitti2015": ("image_2", "image_3", "disp_occ_0", "calib_cam_to_cam", ("P_rect_02", "P_rect_03")),
        "kitti2012": ("colored_0", "colored_1", "disp_occ", "calib", ("P2", "P3"))}[layout]
    left, right = _images(seed=1)
    write_png(tmp_path / left_dir / "000003_10.png", left)
    write_png(tmp_path / right_dir / "000003_10.png", right)
    write_png(tmp_path / left_dir / "000003_11.png", left)  # the frame without ground truth: not listed
    raw = np.zeros((24, 40), np.uint16)
    raw[2:, :] = 256 * 12 + 128  # 12.5 px; row 0-1 invalid (0)
    (tmp_path / disp_dir).mkdir()
    cv2.imwrite(str(tmp_path / disp_dir / "000003_10.png"), raw)
    (tmp_path / calib_dir).mkdir()
    fx, b = 721.5377, 0.54
    p2 = f"{fx} 0 609.5 44.85 0 {fx} 172.8 0.2163 0 0 1 0.002745"
    p3 = f"{fx} 0 609.5 {44.85 - fx * b} 0 {fx} 172.8 0.2163 0 0 1 0.002745"
    (tmp_path / calib_dir / "000003.txt").write_text(f"P0: 1 0 0 0 0 1 0 0 0 0 1 0\n{keys[0]}: {p2}\n{keys[1]}: {p3}\n")
    assert detect_format(tmp_path) == "kitti"
    ds = open_dataset(tmp_path)
    assert len(ds) == 1
    item = ds[0]
    assert item["frame_id"] == "000003_10" and item["benchmark"] == layout
    assert np.isnan(item["disparity"][:2]).all() and np.all(item["disparity"][2:] == 12.5)
    assert item["calibration"]["fx"] == pytest.approx(fx)
    assert item["calibration"]["baseline_m"] == pytest.approx(b)


def test_benchmark_errors_name_the_file(tmp_path):
    _middlebury_scene(tmp_path / "s")
    write_png(tmp_path / "s" / "im1.png", np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(DataError, match="im1.png"):
        open_dataset(tmp_path)[0]
    (tmp_path / "s" / "calib.txt").write_text("cam0=[1 0 0; 0 1 0; 0 0 1]\n")
    with pytest.raises(DataError, match="calib.txt.*cam1"):
        open_dataset(tmp_path)[0]
