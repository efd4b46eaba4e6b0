"""The GenICam driver on the real GenTL path: harvesters + genicam's simulated cameras (viky.cti), nothing faked.

Serial "0" is the left camera, "1" the right one (layout VIKY: RGB planes and their luminance as RGB and NIR).
Faults are injected through harvesters itself (destroying the ImageAcquirer, closing the GenTL device handle),
holding the driver's own device lock because harvesters crashes when entered from two threads at once.
"""

from __future__ import annotations

import dataclasses
import threading
import time

import cv2
import h5py
import numpy as np
import pytest

from hardware_libs import fail_if_missing, missing_library, threads_left_after

MISSING = [missing_library("harvesters.core", "harvesters"), missing_library("genicam.genapi", "genicam")]

from acquisition.capture import run_capture  # noqa: E402
from acquisition.drivers.genicam import find_device, list_devices, make_harvester, open_rgbnir_camera  # noqa: E402
from acquisition.drivers.genicam_layout import FS1600D, VIKY, CameraSettings, SensorSettings  # noqa: E402
from acquisition.drivers.genicam_nodes import FeatureError, describe_device  # noqa: E402
from acquisition.drivers.rig import hardware_rig  # noqa: E402
from acquisition.drivers.viky import (host_clock_synchroniser, main, nominal_calibration, open_viky_rig,  # noqa: E402
                                      viky_cti_path, viky_settings)
from acquisition.storage import SequenceWriter  # noqa: E402
from acquisition.verify import verify_sequence  # noqa: E402

FPS = 5.0
H, W = 120, 160
STREAMS = ("rgb_left", "rgb_right", "nir_left", "nir_right")


@pytest.fixture(autouse=True)
def no_thread_left_running():
    fail_if_missing(MISSING)
    before = set(threading.enumerate())
    yield
    assert threads_left_after(before) == []


@pytest.fixture
def harvester():
    h = make_harvester([viky_cti_path()])
    yield h
    h.reset()


def test_discovery_by_serial_number(harvester):
    devices = list_devices(harvester)
    assert sorted(d["serial_number"] for d in devices) == ["0", "1", "2"]
    assert {d["model"] for d in devices} == {"Viky"}
    assert find_device(harvester, "1")["id"] == "VikyTL_DEV_green"
    with pytest.raises(ValueError, match=r"no device with serial number '7'.*'0 \(Viky\)', '1 \(Viky\)'"):
        find_device(harvester, "7")
    with pytest.raises(ValueError, match="does not exist"):
        make_harvester(["/nonexistent/producer.cti"])


def test_two_devices_open_as_left_and_right_camera_and_take_their_settings(harvester):
    cameras = [open_rgbnir_camera(harvester, side, serial, VIKY, viky_settings(112, 144, 25.0))[0]
               for side, serial in (("left", "0"), ("right", "1"))]
    try:
        assert [c.name for c in cameras] == ["rgb_left+nir_left", "rgb_right+nir_right"]
        for camera in cameras:
            nodes = camera.acquirer.remote_device.node_map
            assert (nodes.Width.value, nodes.Height.value, nodes.PixelFormat.value) == (144, 112, "RGBa8")
            assert nodes.AcquisitionFrameRate.value == 25.0
        description = describe_device(cameras[0].acquirer.remote_device.node_map)
        assert description["PixelFormat entries"] == ("RGBa8", "Mono8") and "SourceSelector" not in description
        cameras[0].start()
        frames = None
        while frames is None:
            frames = cameras[0].read(1.0)
        rgb, nir = frames
        assert (rgb.stream, nir.stream) == ("rgb_left", "nir_left") and rgb.image.shape == (112, 144, 3)
        np.testing.assert_array_equal(nir.image, cv2.cvtColor(rgb.image, cv2.COLOR_RGB2GRAY))
        assert rgb.timestamp_source == nir.timestamp_source == "host"  # viky buffers carry no timestamp
        assert rgb.timestamp_ns == nir.timestamp_ns and abs(rgb.timestamp_ns - time.time_ns()) < 2e9
        assert np.isnan(rgb.exposure_us) and np.isnan(rgb.gain_db) and rgb.frame_number >= 1
    finally:
        for camera in cameras:
            camera.close()
    assert not any(c.acquirer.is_valid() for c in cameras)


@pytest.mark.parametrize("settings, error, match", [
    (CameraSettings(rgb=SensorSettings(exposure_us=8000.0)), FeatureError,
     r"left Viky serial 0 \(Viky.*rgb sensor\) has no feature 'ExposureTime'"),
    (CameraSettings(nir=SensorSettings(gain_db=3.0)), FeatureError, r"nir sensor\) has no feature 'Gain'"),
    (CameraSettings(trigger_source="Line0"), FeatureError, "has no feature 'TriggerSelector'"),
    (CameraSettings(rgb=SensorSettings(width=5000)), ValueError, r"Width = 5000 lies outside .* \[100, 800\]"),
    (CameraSettings(rgb=SensorSettings(pixel_format="BayerRG8")), ValueError,
     r"PixelFormat = 'BayerRG8' is not one of the device's entries \('RGBa8', 'Mono8'\)"),
    (CameraSettings(frame_rate_hz=500.0), ValueError, r"AcquisitionFrameRate = 500.0 lies outside"),
])
def test_what_the_node_map_lacks_or_refuses_is_a_clear_error(harvester, settings, error, match):
    with pytest.raises(error, match=match):
        open_rgbnir_camera(harvester, "left", "0", VIKY, settings)
    camera, = open_rgbnir_camera(harvester, "left", "0", VIKY, viky_settings())  # the failed open released it
    camera.close()


def test_the_fs1600d_layout_names_what_a_single_stream_device_lacks(harvester):
    with pytest.raises(FeatureError, match=r"has 1 data stream\(s\), but layout 'JAI FS-1600D-10GE' expects the "
                                           r"nir sensor on data stream 1"):
        open_rgbnir_camera(harvester, "left", "0", FS1600D)
    with pytest.raises(FeatureError, match=r"has no feature 'SourceSelector', so it cannot address sensor "
                                           r"'Source0'"):
        open_rgbnir_camera(harvester, "left", "0", FS1600D, nir_serial="1")


def _read_frames(root):
    out = {}
    with h5py.File(root / "storage.hdf5", "r") as f:
        for frame_id, group in f["frame"].items():
            out[frame_id] = dict(group.attrs), dict(group["image"].attrs)
    return out


def test_n_frames_per_camera_through_the_synchroniser_and_storage_into_the_released_layout(tmp_path):
    n = 10
    source, cameras = open_viky_rig(settings=viky_settings(H, W, FPS), triggers=n)
    sync = host_clock_synchroniser(FPS)
    report = run_capture(source, sync, SequenceWriter(tmp_path, nominal_calibration(H, W), frames_per_file=None))
    assert report.stopped == "source ended" and source.close_errors == []
    assert report.sync.frames_in >= 2 * n + 2 * (n - 2)  # every left buffer, nearly every right one
    assert n // 2 <= report.stored <= n  # the clock estimator's warm-up and the cut at the end may cost some
    check = verify_sequence(tmp_path)
    assert check.ok and sorted(check.frames) == check.frames and len(check.frames) == report.stored
    for frame_id, (attrs, image_attrs) in _read_frames(tmp_path).items():
        assert all(attrs[f"{s}_timestamp_source"] == "host" for s in STREAMS)
        assert attrs["rgb_left_timestamp_ns"] == attrs["nir_left_timestamp_ns"] == int(frame_id)
        # right-camera times are stored corrected by the estimated start lag, which the estimator refines
        # between the two streams of one buffer; only the left camera's are raw host arrival times
        assert abs(attrs["rgb_right_timestamp_ns"] - attrs["nir_right_timestamp_ns"]) <= sync.tolerance_ns
        assert attrs["align_error"] <= sync.tolerance_ns / 1e6 and attrs["lidar_timestamp_ns"] == -1
        assert np.isnan(image_attrs["rgb_exposure_left"])  # the simulator reports no exposure
        rgb = cv2.cvtColor(cv2.imread(str(tmp_path / frame_id / "rgb/left.png")), cv2.COLOR_BGR2RGB)
        nir = cv2.imread(str(tmp_path / frame_id / "nir/left.png"), cv2.IMREAD_UNCHANGED)
        assert rgb.shape == (H, W, 3) and rgb.std() > 0
        np.testing.assert_array_equal(nir, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    assert not any(c.acquirer.is_valid() for c in cameras)  # closing the source released the devices


FAULTS = {"destroy the ImageAcquirer": (lambda acquirer: acquirer.destroy(), "its GenTL device was destroyed"),
          "close the GenTL device handle": (lambda acquirer: acquirer.device.module.close(), "GenTL exception"),
          "stop its streaming (a dead link)": (lambda acquirer: acquirer.remote_device.node_map.AcquisitionStop
                                               .execute(), "no image for")}


@pytest.mark.parametrize("fault", FAULTS)
def test_a_device_destroyed_mid_capture_stops_the_capture_cleanly(tmp_path, fault):
    action, match = FAULTS[fault]
    settings = dataclasses.replace(viky_settings(H, W, FPS), stall_timeout_s=1.0)
    source, (left, right) = open_viky_rig(settings=settings)
    writer = SequenceWriter(tmp_path, nominal_calibration(H, W), frames_per_file=2)
    stop, started, done = threading.Event(), time.monotonic(), []

    def inject(report):
        if not done and report.stored >= 3:
            with right.lock:  # the driver's lock: nothing else is inside harvesters for this device now
                action(right.acquirer)
            done.append(report.stored)
        if time.monotonic() - started > 30:  # a guard, so a broken fault path fails instead of hanging
            stop.set()

    report = run_capture(source, host_clock_synchroniser(FPS), writer, stop=stop, on_status=inject,
                         status_every_s=0.0)
    assert done, "the fault was never injected"
    assert report.stopped.startswith("error: device fault: camera right Viky serial 1 (rgb_right+nir_right): ")
    assert match in report.stopped
    check = verify_sequence(tmp_path)
    assert check.clean and len(check.frames) == report.stored >= 3
    writer.close()  # the capture has ended: the folder's lock is free for the next one
    with SequenceWriter(tmp_path, nominal_calibration(H, W)) as again:
        assert not again.recovery.removed_anything
    assert not left.acquirer.is_valid()


def test_clean_shutdown_releases_the_devices_for_the_next_capture(tmp_path):
    stop = threading.Event()
    source, cameras = open_viky_rig(settings=viky_settings(H, W, FPS))
    report = run_capture(source, host_clock_synchroniser(FPS), None, stop=stop,
                         on_status=lambda r: stop.set() if r.synced >= 2 else None, status_every_s=0.0)
    assert report.stopped == "stopped" and report.synced >= 2 and source.close_errors == []
    assert not any(c.acquirer.is_valid() for c in cameras)
    # the same serials open again, from the command line this time
    assert main(["--out", str(tmp_path), "--frames", "8", "--fps", str(FPS), "--size", str(H), str(W)]) == 0
    check = verify_sequence(tmp_path)
    assert check.ok and len(check.frames) >= 4


def test_the_hardware_rig_releases_its_cameras_when_the_lidar_cannot_be_reached(tmp_path):
    fail_if_missing([missing_library("ouster.sdk.core", "ouster-sdk")])
    np.savez(tmp_path / "calibration.npz", **nominal_calibration(H, W))
    with pytest.raises(RuntimeError, match=r"127\.0\.0\.1/api/v1/sensor/metadata"):  # no sensor on loopback
        hardware_rig(viky_cti_path(), "0", "1", "127.0.0.1", str(tmp_path / "calibration.npz"), layout=VIKY,
                     settings=viky_settings(H, W, FPS))
    harvester = make_harvester([viky_cti_path()])  # one Harvester per producer at a time sees its devices
    try:
        camera, = open_rgbnir_camera(harvester, "left", "0", VIKY, viky_settings())  # released: it opens again
        camera.close()
    finally:
        harvester.reset()
