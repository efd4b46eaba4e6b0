"""PFM / PNG / camera_data readers, on hand-made files and on the real SceneFlow sample frames."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from conftest import require_shared

from rgbnir_jax.data import DataError, read_camera_data, read_pfm, read_png, write_pfm, write_png
from rgbnir_jax.data.sceneflow import load_sceneflow_frame, sceneflow_frames


@pytest.mark.parametrize("little", [True, False])
def test_pfm_endianness_and_bottom_up_rows(tmp_path, little):
    # rows in the file: bottom row first; 2x3 image whose top row is [1, 2, 3]
    body = struct.pack(("<" if little else ">") + "6f", 4, 5, 6, 1, 2, 3)
    path = tmp_path / "a.pfm"
    path.write_bytes(b"Pf\n3 2\n" + (b"-1.0\n" if little else b"1.0\n") + body)
    np.testing.assert_array_equal(read_pfm(path), [[1, 2, 3], [4, 5, 6]])
    data = np.random.default_rng(0).normal(size=(5, 4, 3)).astype(np.float32)
    write_pfm(tmp_path / "b.pfm", data, little_endian=little)
    np.testing.assert_array_equal(read_pfm(tmp_path / "b.pfm"), data)


def test_pfm_bad_files(tmp_path):
    bad = tmp_path / "bad.pfm"
    bad.write_bytes(b"P6\n3 2\n-1.0\n" + bytes(24))
    with pytest.raises(DataError, match="bad.pfm.*header"):
        read_pfm(bad)
    short = tmp_path / "short.pfm"
    short.write_bytes(b"Pf\n3 2\n-1.0\n" + bytes(20))
    with pytest.raises(DataError, match="short.pfm.*truncated"):
        read_pfm(short)


def test_png_round_trip_and_truncated(tmp_path):
    img = np.random.default_rng(0).integers(0, 256, (6, 7, 3), dtype=np.uint8)
    write_png(tmp_path / "x.png", img)
    np.testing.assert_array_equal(read_png(tmp_path / "x.png"), img)
    write_png(tmp_path / "g.png", img[..., :1])
    assert read_png(tmp_path / "g.png", gray=True).shape == (6, 7, 1)
    raw = (tmp_path / "x.png").read_bytes()
    (tmp_path / "t.png").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DataError, match="t.png.*truncated"):
        read_png(tmp_path / "t.png")


def test_sceneflow_pfm_values_real_sample():
    root = require_shared("data/sceneflow_sampler")
    path = root / "Driving" / "disparity" / "0400.pfm"
    raw = path.read_bytes()
    header_end = raw.index(b"\n", raw.index(b"\n", raw.index(b"\n") + 1) + 1) + 1
    assert raw[:2] == b"Pf" and float(raw[raw.rindex(b"\n", 0, header_end - 1) + 1:header_end]) < 0
    disp = read_pfm(path)
    assert disp.shape == (540, 960)
    # the first stored float is the bottom-left pixel, little-endian (negative scale)
    first = struct.unpack("<f", raw[header_end:header_end + 4])[0]
    last = struct.unpack("<f", raw[-4:])[0]
    assert disp[-1, 0] == first and disp[0, -1] == last
    # Driving: the road at the bottom is near (large disparity), the top is far
    assert disp[-20:].mean() > 3 * disp[:20].mean()
    assert np.isfinite(disp).all() and disp.min() > 0


def test_sceneflow_frame_and_camera_data():
    root = require_shared("data/sceneflow_sampler")
    cams = read_camera_data(root / "FlyingThings3D" / "camera_data.txt")
    L, R = cams[6]["L"], cams[6]["R"]
    assert L.shape == (4, 4) and np.isclose(np.linalg.norm(R[:3, 3] - L[:3, 3]), 1.0, atol=1e-3)
    assert sceneflow_frames(root / "FlyingThings3D") == ["0006"]
    frame = load_sceneflow_frame(root / "FlyingThings3D", "0006")
    assert frame["rgb_left"].shape == (540, 960, 3) and frame["material"].dtype == np.int32
    assert frame["K"][0, 0] == 1050 and frame["K"][0, 2] == 479.5 and "camera" in frame
    assert frame["object_index"].max() > 0
