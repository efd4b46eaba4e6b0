"""Hardware drivers without hardware: the missing-library message, pixel conversion, a fake GenTL acquirer."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from acquisition.__main__ import main
from acquisition.drivers import genicam, ouster
from acquisition.drivers.threaded import ThreadedSource


@pytest.fixture
def no_hardware_libraries(monkeypatch):
    for name in ("harvesters", "harvesters.core", "ouster", "ouster.sdk"):
        monkeypatch.setitem(sys.modules, name, None)  # import of these now fails


def test_missing_libraries_name_the_pip_extra(no_hardware_libraries):
    with pytest.raises(ImportError, match=r"harvesters.*rgbnir-jax\[hardware\]"):
        genicam.make_harvester(["producer.cti"])
    with pytest.raises(ImportError, match=r"ouster-sdk.*rgbnir-jax\[hardware\]"):
        ouster.OusterLidar.connect("os1.local")


def test_hardware_cli_exits_with_the_message(no_hardware_libraries, tmp_path):
    with pytest.raises(SystemExit, match=r"rgbnir-jax\[hardware\]"):
        main(["capture", "--genicam-cti", "x.cti", "--left-serial", "A", "--right-serial", "B", "--ouster-host", "h",
              "--calibration", "c.npz", "--out", str(tmp_path)])


def test_bayer_and_mono_conversion():
    bayer = np.zeros((4, 6), np.uint8)
    bayer[0::2, 0::2] = 200  # red sites of an RGGB mosaic
    rgb = genicam.to_image("rgb_left", bayer.ravel(), 4, 6, "BayerRG8")
    assert rgb.shape == (4, 6, 3) and rgb[..., 0].mean() > rgb[..., 2].mean()
    nir = genicam.to_image("nir_left", np.full(24, 0x1234, np.uint16), 4, 6, "Mono16")
    assert nir.shape == (4, 6) and nir.dtype == np.uint8 and np.all(nir == 0x12)
    with pytest.raises(ValueError, match="pixel_format"):
        genicam.to_image("nir_left", bayer.ravel(), 4, 6, "BayerRG8")


class FakeNode:
    def __init__(self, value):
        self.value = value


class FakeAcquirer:
    """Enough of a harvesters ImageAcquirer: node map, start/stop, fetch() as a context manager."""

    def __init__(self, frames):
        nodes = types.SimpleNamespace(TriggerMode=FakeNode("Off"), TriggerSource=FakeNode("Software"),
                                      ExposureTime=FakeNode(8000.0), Gain=FakeNode(2.0), PixelFormat=FakeNode("Mono8"))
        self.remote_device = types.SimpleNamespace(node_map=nodes)
        self.frames = list(frames)
        self.started = False

    def start(self):
        self.started = True

    def stop(self):
        self.started = False

    def fetch(self, timeout):
        if not self.frames:
            raise type("TimeoutException", (Exception,), {})()
        t, data = self.frames.pop(0)
        component = types.SimpleNamespace(data=data, height=2, width=3)
        return FakeBuffer(types.SimpleNamespace(components=[component]), t)


class FakeBuffer:
    """A fetched buffer: payload, timestamp_ns, frame_id, usable with `with`."""

    def __init__(self, payload, timestamp_ns):
        self.payload, self.timestamp_ns, self.frame_id = payload, timestamp_ns, 7

    def __enter__(self):
        return self

    def __exit__(self, *args):
        return False


def test_genicam_stream_reads_frames_and_times_out():
    acquirer = FakeAcquirer([(123_456_789, np.arange(6, dtype=np.uint8))])
    stream = genicam.GenICamStream("nir_right", acquirer)
    stream.start()
    assert acquirer.started and acquirer.remote_device.node_map.TriggerMode.value == "On"
    frame = stream.read(0.1)
    assert frame.stream == "nir_right" and frame.timestamp_ns == 123_456_789 and frame.exposure_us == 8000.0
    assert frame.gain_db == 2.0 and frame.image.shape == (2, 3) and frame.frame_number == 7
    assert stream.read(0.1) is None
    with pytest.raises(ValueError, match="name"):
        genicam.GenICamStream("rgb_middle", acquirer)


def test_threaded_source_merges_streams_until_the_trigger_count():
    streams = [genicam.GenICamStream(name, FakeAcquirer([(k * 100, np.zeros(6, np.uint8)) for k in range(5)]),
                                     hardware_trigger=None) for name in ("nir_left", "nir_right")]
    for s in streams:
        s.acquirer.remote_device.node_map.PixelFormat.value = "Mono8"
    source = ThreadedSource([s for s in streams], None, triggers=None, poll_s=0.01)
    events = []
    for event in source.events():
        events.append(event)
        if len(events) == 10:
            source.close()
    assert sorted((e.stream, e.timestamp_ns) for e in events) == sorted(
        (name, k * 100) for name in ("nir_left", "nir_right") for k in range(5))


def test_ouster_scan_conversion():
    xyz = np.zeros((2, 4, 3), np.float32)
    xyz[0, :, 0] = [1, 2, 3, 4]  # the second row has no returns
    scan = ouster.scan_from_xyz(xyz, np.array([10, 20, 30, 40]))
    assert scan.points.shape == (4, 3) and scan.timestamp_ns == 30
    with pytest.raises(ValueError, match="column_timestamps_ns"):
        ouster.scan_from_xyz(xyz, np.array([1, 2]))
