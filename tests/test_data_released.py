"""The released-layout reader on a tiny HDF5 + PNG dataset built here by hand (h5py + OpenCV)."""

from __future__ import annotations

import cv2
import h5py
import numpy as np
import pytest

from rgbnir_jax.data import DataError, open_dataset
from rgbnir_jax.data import lidar

H, W = 24, 32
K = np.array([[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]])


def write_images(frame_dir, seed):
    rng = np.random.default_rng(seed)
    for sub in ("rgb", "nir"):
        (frame_dir / sub).mkdir(parents=True)
        for side in ("left", "right"):
            shape = (H, W, 3) if sub == "rgb" else (H, W)
            cv2.imwrite(str(frame_dir / sub / f"{side}.png"), rng.integers(0, 256, shape, dtype=np.uint8))


def write_h5(path, frames, *, calibration=True):
    with h5py.File(path, "w") as f:
        if calibration:
            c = f.create_group("calibration")
            c.attrs["mtx_left"], c.attrs["mtx_right"] = K, K
            c.attrs["dist_left"], c.attrs["R"] = np.zeros(5), np.eye(3)
            c.attrs["T"], c.attrs["image_size"] = np.array([-133.0, 0, 0]), np.array([W, H])
        for fid, spec in frames.items():
            g = f.create_group(f"frame/{fid}")
            g.create_dataset("lidar/points", data=spec["points"])
            g.create_group("image").attrs["rgb_exposure_left"] = 1234.0
            g.attrs["condition"] = spec.get("condition", "night")
            g.attrs["rgb_left_timestamp_ns"] = 17
            if "gt" in spec:
                g.create_dataset("disparity/gt", data=spec["gt"])
            for key in ("bpnet", "bpnet_occ_map"):
                if key in spec:
                    g.create_dataset(f"disparity/{key}", data=spec[key])
            for key, value in spec.get("attrs", {}).items():
                g.attrs[key] = value


def lidar_points_for(cam_mm):
    """LiDAR-frame metres of camera-frame millimetre points, through the release's transform."""
    homo = np.concatenate([cam_mm, np.ones((len(cam_mm), 1))], 1)
    return (lidar.JAI_TRANSFORM_LEFT_MM @ homo.T).T[:, :3] / 1000.0


@pytest.fixture
def dataset(tmp_path):
    seq = tmp_path / "seq_a"
    cam = np.array([[0.0, 0.0, 2000.0], [100.0, 50.0, 1000.0], [5000.0, 0.0, 1000.0]])  # last: outside
    frames = {}
    for i in range(3):
        write_images(seq / f"1700000000{i}", i)
        frames[f"1700000000{i}"] = {"points": np.concatenate([lidar_points_for(cam), np.zeros((1, 3))])}
    write_h5(seq / "0.hdf5", {k: frames[k] for k in list(frames)[:2]})
    write_h5(seq / "1.hdf5", {k: frames[k] for k in list(frames)[2:]})  # frames merged over files
    syn = tmp_path / "seq_syn"
    write_images(syn / "0000", 9)
    write_h5(syn / "storage.hdf5", {"0000": {"points": np.zeros((0, 3)), "condition": "day",
                                             "gt": np.full((H, W), 3.5, np.float32)}})
    return tmp_path


def test_reads_every_hdf5_and_projects_lidar(dataset):
    ds = open_dataset(dataset / "seq_a")
    assert len(ds) == 3
    item = ds[2]
    assert item["frame_id"] == "17000000002" and item["condition"] == "night"
    assert item["rgb_left"].shape == (H, W, 3) and item["nir_right"].shape == (H, W, 1)
    assert item["nir_left"].dtype == np.uint8
    cv_img = cv2.imread(str(dataset / "seq_a" / "17000000002" / "rgb" / "left.png"))
    np.testing.assert_array_equal(item["rgb_left"], cv_img[..., ::-1])
    cal = item["calibration"]
    assert cal["fx"] == 40.0 and np.isclose(cal["baseline_m"], 0.133)
    # hand-computed: (0, 0, 2000 mm) -> (15.5, 11.5), d = 40 * 133 / 2000 = 2.66;
    # (100, 50, 1000) -> (19.5, 13.5), d = 5.32; the third point is outside, the zero point invalid
    uvd = item["lidar_uvd"][np.argsort(item["lidar_uvd"][:, 2])]
    np.testing.assert_allclose(uvd, [[15.5, 11.5, 2.66], [19.5, 13.5, 5.32]], atol=1e-3)
    disp = item["disparity"]
    assert np.isclose(disp[12, 16], 2.66, atol=1e-3) or np.isclose(disp[11, 16], 2.66, atol=1e-3)
    assert np.isnan(disp).sum() == H * W - 2
    assert item["exposure"]["rgb_exposure_left"] == 1234.0
    assert int(item["attrs"]["rgb_left_timestamp_ns"]) == 17


def test_synthetic_and_multi_sequence(dataset):
    ds = open_dataset(dataset)
    assert len(ds) == 4
    syn = [ds[i] for i in range(4) if ds[i]["frame_id"] == "0000"][0]
    assert syn["condition"] == "day" and syn["source"] == "synthetic"
    assert np.all(syn["disparity"] == 3.5) and syn["lidar_uvd"].shape == (0, 3)


def test_missing_entries_error_or_ignore(dataset):
    write_images(dataset / "seq_a" / "17000000009", 5)
    with pytest.raises(DataError, match="17000000009.*no entry"):
        open_dataset(dataset / "seq_a")
    ds = open_dataset(dataset / "seq_a", ignore_missing=True)
    assert len(ds) == 3 and len(ds.missing) == 1


def test_bad_data_named_or_skipped(dataset):
    seq = dataset / "seq_a"
    png = seq / "17000000001" / "nir" / "left.png"
    png.write_bytes(png.read_bytes()[:40])
    with pytest.raises(DataError, match="17000000001/nir/left.png"):
        open_dataset(seq)[1]
    ds = open_dataset(seq, on_error="skip")
    assert ds[1]["frame_id"] == "17000000002" and ds.skipped == 1
    # an HDF5 without the frame group
    bad = dataset / "seq_b"
    write_images(bad / "0001", 3)
    with h5py.File(bad / "storage.hdf5", "w") as f:
        f.create_group("calibration")
    with pytest.raises(DataError, match="storage.hdf5.*'frame'"):
        open_dataset(bad)


def test_nan_ground_truth_is_an_error(dataset):
    syn = dataset / "seq_syn"
    with h5py.File(syn / "storage.hdf5", "a") as f:
        gt = f["frame/0000/disparity/gt"]
        data = gt[()]
        data[3, 4] = np.nan
        gt[...] = data
    with pytest.raises(DataError, match="storage.hdf5.*0000.*non-finite"):
        open_dataset(syn)[0]


def test_lidar_matrix_argument(dataset, tmp_path):
    np.save(tmp_path / "jai.npy", lidar.JAI_TRANSFORM_LEFT_MM)
    a = open_dataset(dataset / "seq_a", lidar_to_camera=str(tmp_path / "jai.npy"))[0]["lidar_uvd"]
    b = open_dataset(dataset / "seq_a")[0]["lidar_uvd"]
    np.testing.assert_allclose(a, b, atol=1e-4)
    c = open_dataset(dataset / "seq_a", lidar_to_camera=np.eye(4))[0]["lidar_uvd"]
    assert c.shape != b.shape or not np.allclose(c, b)


def test_flagged_frames_are_skipped_counted_and_logged(tmp_path, caplog):
    seq = tmp_path / "seq"
    flags = {"f0": {}, "f1": {"align_error": True}, "f2": {"align_error": False, "exposure_error": np.bool_(True)},
             "f3": {"align_error": 0.4, "exposure_error": 0.0},  # a capture's numbers within the limits
             "f4": {"align_error": 2.5}, "f5": {"exposure_error": 0.1}, "f6": {"lidar_align_error": 80.0},
             "f7": {"exposure_error": np.int64(1)}, "f8": {"align_error": np.nan}}
    for i, fid in enumerate(flags):
        write_images(seq / fid, i)
    write_h5(seq / "0.hdf5", {fid: {"points": np.zeros((0, 3)), "attrs": a} for fid, a in flags.items()})
    with caplog.at_level("INFO", logger="rgbnir_jax.data.released"):
        ds = open_dataset(seq)  # the filtered frames' folders are not reported as missing entries
    assert sorted(ds[i]["frame_id"] for i in range(len(ds))) == ["f0", "f3", "f6"]
    assert ds.filtered == {"align_error": 3, "exposure_error": 3}
    assert sorted(r for _, r in ds.filtered_frames) == ["align_error"] * 3 + ["exposure_error"] * 3
    assert "skipped 6 frames flagged" in caplog.text
    assert len(open_dataset(seq, filter_errors=False)) == 9
    assert len(open_dataset(seq, max_align_error_ms=3.0, max_exposure_error=0.2)) == 5  # + f4, f5


def test_pseudo_ground_truth_with_its_mask_else_lidar(dataset):
    seq = dataset / "seq_a"
    bpnet = np.full((H, W), 20.0, np.float32)
    bpnet[0, 0], bpnet[0, 1], bpnet[0, 2], bpnet[0, 3] = 11.9, np.nan, np.inf, 12.0
    occ = np.zeros((H, W), np.uint8)
    occ[5, 6:9] = 1
    with h5py.File(seq / "0.hdf5", "a") as f:
        f["frame/17000000000"].create_dataset("disparity/bpnet", data=bpnet)
        f["frame/17000000000"].create_dataset("disparity/bpnet_occ_map", data=occ)
    ds = open_dataset(seq, supervision="pseudo")
    item = ds[0]
    assert item["dense_gt"] == "pseudo" and item["lidar"] is False
    unknown = ~np.isfinite(item["disparity"])
    expected = np.zeros((H, W), bool)
    expected[0, :3] = True  # below 12 px, NaN, inf
    expected[5, 6:9] = True  # occluded
    np.testing.assert_array_equal(unknown, expected)
    assert item["disparity"][0, 3] == 12.0 and item["disparity"][10, 10] == 20.0
    assert len(item["lidar_uvd"]) == 2  # the points are still there for evaluation
    # a frame without BPNet falls back to its LiDAR points, and supervision="lidar" ignores BPNet
    other = ds[1]
    assert other["dense_gt"] == "none" and other["lidar"] is True and np.isfinite(other["disparity"]).sum() == 2
    plain = open_dataset(seq)[0]
    assert plain["dense_gt"] == "none" and plain["lidar"] is True and np.isfinite(plain["disparity"]).sum() == 2
    visible = open_dataset(seq, supervision="pseudo", occ_means="visible")[0]
    assert np.isfinite(visible["disparity"]).sum() == 3
    with pytest.raises(ValueError, match="supervision"):
        open_dataset(seq, supervision="bpnet")


def test_the_files_lidar_matrix_is_used_unless_overridden(dataset):
    seq = dataset / "seq_a"
    default = open_dataset(seq)[0]
    assert default["calibration"]["lidar_to_camera_source"] == "release"
    # a capture's matrix: LiDAR axes (x forward, y left, z up) to the camera, 50 mm below the camera
    m = np.array([[0.0, -1, 0, 0], [0, 0, -1, 50.0], [1, 0, 0, 0], [0, 0, 0, 1]])
    cam = np.array([[0.0, 0.0, 2000.0, 1.0]])
    points = (np.linalg.inv(m) @ cam.T).T[:, :3] / 1000.0
    with h5py.File(seq / "0.hdf5", "a") as f:
        f["calibration"].attrs["lidar_to_left"] = m
        del f["frame/17000000000/lidar/points"]
        f["frame/17000000000"].create_dataset("lidar/points", data=points)
    item = open_dataset(seq)[0]
    assert item["calibration"]["lidar_to_camera_source"] == "file"
    np.testing.assert_allclose(item["lidar_uvd"], [[15.5, 11.5, 2.66]], atol=1e-4)
    forced = open_dataset(seq, lidar_to_camera=lidar.DEFAULT_LIDAR_TO_LEFT_MM)[0]
    assert forced["calibration"]["lidar_to_camera_source"] == "argument"
    assert forced["lidar_uvd"].shape != (1, 3) or not np.allclose(forced["lidar_uvd"][:, :2], [[15.5, 11.5]])


def test_pseudo_supervision_from_the_training_config(dataset):
    from rgbnir_jax.data.pipeline import make_pipeline
    from rgbnir_jax.training.config import base_config, folder_source, validate
    from rgbnir_jax.training.data import build_source

    seq = dataset / "seq_a"
    with h5py.File(seq / "0.hdf5", "a") as f:
        f["frame/17000000000"].create_dataset("disparity/bpnet", data=np.full((H, W), 30.0, np.float32))
    cfg = base_config("feature_fusion")
    cfg.data.train = folder_source(str(seq), supervision="pseudo")
    validate(cfg)
    source, _ = build_source(cfg.data, num_items=3, seed=0)
    batch = next(iter(make_pipeline(source, batch_size=3, crop=(H, W), shuffle=False, augment=False)))
    by_id = dict(zip(batch["frame_id"], zip(batch["dense_gt"], batch["lidar"], batch["valid"].sum((1, 2)))))
    assert by_id["17000000000"] == ("pseudo", False, H * W)
    assert by_id["17000000001"] == ("none", True, 2)  # no BPNet here: its LiDAR points
    cfg.data.train = folder_source(str(seq), supervision="bpnet")
    with pytest.raises(ValueError, match="config.data.train.supervision"):
        validate(cfg)
    cfg.data.train = folder_source(str(seq), lidar_to_camera=str(dataset / "none.npy"))
    with pytest.raises(FileNotFoundError, match="config.data.train.lidar_to_camera"):
        validate(cfg)


def test_malformed_calibration_is_a_data_error_naming_it(dataset):
    seq = dataset / "seq_a"
    with h5py.File(seq / "0.hdf5", "a") as f:
        f["calibration"].attrs["mtx_left"] = np.zeros(5)  # the IndexError of issue 28
    with pytest.raises(DataError, match="calibration/mtx_left must be a finite 3 x 3"):
        open_dataset(seq)[0]
