"""Simulated rig -> capture -> reading back: the acceptance capture, the round trip and interactive mode."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time

import cv2
import h5py
import numpy as np
import pytest

from acquisition.__main__ import main
from acquisition.capture import run_capture
from acquisition.frame_sources import PatternFrameSource, RenderedFrameSource
from acquisition.simulated import RigSettings, SimulatedRig
from acquisition.storage import SequenceWriter
from acquisition.sync import FrameSynchroniser
from acquisition.verify import verify_sequence
from conftest import REPO_ROOT


def test_cli_capture_40_frames_with_jitter_and_drops_keeps_only_tight_frames(tmp_path):
    out = tmp_path / "seq"
    assert main(["capture", "--simulate", "--frames", "40", "--jitter-ms", "2", "--drop", "0.05", "--seed", "3",
                 "--scene", "pattern", "--out", str(out)]) == 0
    check = verify_sequence(out)
    assert check.clean
    assert 3 <= len(check.frames) < 40  # 2 ms of jitter rejects most triggers, but not all
    assert max(check.spreads_ns.values()) <= 1_000_000
    report = __import__("json").loads((out / "capture_report.json").read_text())
    assert report["stored"] == len(check.frames) == report["sync"]["emitted"]
    assert report["sync"]["incomplete_groups"] > 0 and report["sync"]["out_of_tolerance_groups"] > 0
    assert report["stored"] + report["sync"]["dropped_groups"] == 40


def _read_back(root):
    """The stored frames as dicts, through rgbnir_jax.data.open_dataset when it exists, else h5py + cv2."""
    frames = {}
    for path in sorted(root.glob("*.hdf5")):
        with h5py.File(path, "r") as f:
            calibration = dict(f["calibration"].attrs)
            for frame_id, g in f["frame"].items():
                frames[frame_id] = {
                    "rgb_left": cv2.cvtColor(cv2.imread(str(root / frame_id / "rgb/left.png")), cv2.COLOR_BGR2RGB),
                    "nir_right": cv2.imread(str(root / frame_id / "nir/right.png"), cv2.IMREAD_UNCHANGED),
                    "points": g["lidar/points"][:], "attrs": dict(g.attrs), "image": dict(g["image"].attrs)}
    return calibration, frames


def test_round_trip_rendered_rig_to_disk_and_back(tmp_path):
    source = RenderedFrameSource(height=48, width=64, seed=1, pool=2, lighting="night")
    settings = RigSettings(triggers=24, jitter_ms=0.3, drop=0.0, clock_offset_ms=2.5, seed=1, start_ns=10**18)
    rig = SimulatedRig(settings, source)
    writer = SequenceWriter(tmp_path, rig.calibration(), frames_per_file=10, frame_attrs=rig.frame_attrs())
    report = run_capture(rig, FrameSynchroniser(), writer)
    assert report.stored >= 18  # only the clock estimator's warm-up may be lost
    assert abs(report.offset_ns - 2_500_000) < 200_000
    calibration, frames = _read_back(tmp_path)
    assert len(frames) == report.stored
    K = calibration["mtx_left"]
    baseline_m = np.linalg.norm(calibration["T"]) / 1000.0
    lidar_to_left = calibration["lidar_to_left"].copy()
    lidar_to_left[:3, 3] /= 1000.0
    for frame_id, frame in frames.items():
        k = round((int(frame_id) - settings.start_ns) / 1e8)
        view = source(k)
        np.testing.assert_array_equal(frame["rgb_left"], view.rgb_left)
        np.testing.assert_array_equal(frame["nir_right"], view.nir_right)
        assert frame["image"]["nir_exposure_left"] == pytest.approx(view.exposure_nir_us)
        stamps = [frame["attrs"][f"{s}_timestamp_ns"] for s in ("rgb_left", "rgb_right", "nir_left", "nir_right")]
        assert np.ptp(stamps) <= 1_000_000
        assert abs(frame["attrs"]["lidar_timestamp_ns"] - np.mean(stamps)) <= 50_000_000
        # LiDAR points, moved into the camera with the stored extrinsics, fall on the scene's disparity
        cam = frame["points"] @ lidar_to_left[:3, :3].T + lidar_to_left[:3, 3]
        u = np.rint(K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2]).astype(int)
        v = np.rint(K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]).astype(int)
        inside = (u >= 0) & (u < 64) & (v >= 0) & (v < 48)
        expected = K[0, 0] * baseline_m / cam[inside, 2]
        assert inside.mean() > 0.9
        assert np.median(np.abs(view.disparity_left[v[inside], u[inside]] - expected)) < 0.05
    from rgbnir_jax.data import open_dataset

    # the reader projects with the capture's own LiDAR matrix and keeps the renderer's preset as the condition
    dataset = open_dataset(tmp_path)
    assert len(dataset) == len(frames) and not dataset.filtered
    for i in range(len(dataset)):
        item = dataset[i]
        assert item["condition"] == "night" and item["attrs"]["lighting_preset"] == "night"
        assert item["calibration"]["lidar_to_camera_source"] == "file" and item["lidar"]
        uvd = item["lidar_uvd"]
        assert len(uvd) > 0.5 * len(frames[item["frame_id"]]["points"])
        view = source(round((int(item["frame_id"]) - settings.start_ns) / 1e8))
        u, v = np.rint(uvd[:, 0]).astype(int), np.rint(uvd[:, 1]).astype(int)
        assert np.median(np.abs(view.disparity_left[v, u] - uvd[:, 2])) < 0.05


def test_cli_capture_records_the_condition_and_reads_back_with_lidar(tmp_path):
    from rgbnir_jax.data import open_dataset

    out = tmp_path / "seq"
    assert main(["capture", "--simulate", "--frames", "6", "--scene", "pattern", "--size", "48", "64",
                 "--condition", "indoor", "--out", str(out)]) == 0
    dataset = open_dataset(out)
    assert len(dataset) >= 3
    for i in range(len(dataset)):
        item = dataset[i]
        assert item["condition"] == "indoor" and len(item["lidar_uvd"]) > 0
    # numpy patterns have no lighting: without --condition nothing is recorded and the reader says "unknown"
    rig = SimulatedRig(RigSettings(triggers=1), PatternFrameSource(32, 32))
    assert rig.frame_attrs() == {}
    with pytest.raises(ValueError, match="may not set.*align_error"):
        SequenceWriter(tmp_path / "other", rig.calibration(), frame_attrs={"align_error": 0.0})


def test_interactive_mode_records_only_between_key_presses(tmp_path):
    rig = SimulatedRig(RigSettings(triggers=None, fps=50, seed=2), PatternFrameSource(32, 32))
    writer = SequenceWriter(tmp_path, rig.calibration())
    from acquisition.interactive import KeyControl

    keys = KeyControl(fd=-1)
    lines = []

    def on_status(report):
        lines.append(report.status_line(keys.recording()))
        if len(lines) == 2:
            keys.press("r")  # start recording
        elif len(lines) == 6:
            keys.press(" ")  # stop
        elif len(lines) == 8:
            keys.press("q")

    rig.settings = RigSettings(triggers=None, fps=50, seed=2, realtime=True, start_ns=rig.settings.start_ns)
    report = run_capture(rig, FrameSynchroniser(), writer, recording=keys.recording, stop=keys.stop,
                         on_status=on_status, status_every_s=0.1)
    assert report.stopped == "stopped"
    assert 0 < report.stored < report.synced and report.not_recorded > 0
    assert any(line.startswith("[REC]") for line in lines) and "offset R-L" in lines[-1]
    assert re.search(r"\] synced +\d+\.\d groups/s \(trigger 50 Hz\) \|", lines[-1]), lines[-1]  # not "fps"
    assert len(verify_sequence(tmp_path).frames) == report.stored


def test_interactive_cli_reads_keys_from_a_pipe(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "acquisition", "capture", "--simulate", "--interactive",
                             "--scene", "pattern", "--fps", "40", "--out", str(tmp_path)], cwd=REPO_ROOT, env=env,
                            stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    err = bytearray()
    reader = threading.Thread(target=lambda: [err.extend(c) for c in iter(lambda: proc.stderr.read1(4096), b"")],
                              daemon=True)
    reader.start()

    def wait_for(text: bytes, timeout: float = 120.0):
        deadline = time.monotonic() + timeout
        while text not in err and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert text in err, err.decode()

    wait_for(b"r / space")  # the capture runs (startup time varies with the machine's load)
    proc.stdin.write(b"r")
    proc.stdin.flush()
    wait_for(b"[REC]")
    time.sleep(1.0)
    proc.stdin.write(b"q")
    proc.stdin.flush()
    proc.wait(timeout=60)
    reader.join(timeout=10)
    assert proc.returncode == 0, err.decode()
    assert "stopped: stopped" in err.decode()
    assert len(verify_sequence(tmp_path).frames) > 5
