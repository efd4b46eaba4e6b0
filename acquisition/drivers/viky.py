"""The rig's cameras on the simulated GenTL cameras of `viky.cti` (shipped inside the `genicam` wheel).

viky.cti offers three devices, model "Viky", serial numbers "0", "1", "2", each with one data stream of RGBa8 or
Mono8 pixels, writable Width / Height (100..800 px) / PixelFormat / AcquisitionFrameRate (1..200 Hz), no
exposure, gain, trigger or SourceSelector, and buffers without timestamps.  Serial "0" plays the left camera and
"1" the right one (layout `VIKY`: RGB from the RGB planes, "NIR" from the luminance of the same buffer).  The
frames carry host-clock arrival times.  The simulated cameras free-run, each from its own AcquisitionStart, so
the right camera's frames lag the left's by the time between the two starts (tens of ms);
`host_clock_synchroniser` groups the nearest frames of the two cameras (tolerance 0.4 of the frame period) and
lets the clock-offset estimator measure that lag as if it were a clock offset.

    python -m acquisition.drivers.viky --out DIR --frames 20 --fps 5
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

import numpy as np

from acquisition.drivers import missing_library
from acquisition.drivers.genicam import make_harvester, open_rgbnir_camera
from acquisition.drivers.genicam_layout import VIKY, CameraSettings, SensorSettings
from acquisition.drivers.threaded import ThreadedSource
from acquisition.sync import FrameSynchroniser
from acquisition.capture import run_capture
from acquisition.storage import SequenceWriter
from rgbnir_jax.cli import run_command


def viky_cti_path() -> str:
    """Path of the viky.cti GenTL producer inside the installed `genicam` package."""
    try:
        import genicam
    except ImportError as error:
        raise missing_library("genicam", "the simulated GenTL cameras") from error
    path = os.path.join(os.path.dirname(genicam.__file__), "viky.cti")
    if not os.path.isfile(path):
        raise ValueError(f"the installed genicam package ({os.path.dirname(genicam.__file__)}) has no viky.cti")
    return path


def viky_settings(height: int = 120, width: int = 160, fps: float = 5.0) -> CameraSettings:
    """Settings the simulator accepts: RGBa8 pixels of (height, width) px at `fps` Hz, free-running."""
    return CameraSettings(rgb=SensorSettings(pixel_format="RGBa8", width=width, height=height), frame_rate_hz=fps)


def host_clock_synchroniser(fps: float, **options) -> FrameSynchroniser:
    """A synchroniser for free-running cameras stamped with the host clock at `fps` Hz: tolerance 0.4 of the
    frame period, grouping window and offset-pairing gate 0.45 of it, no LiDAR unless asked.  Free-running
    cameras have no common trigger: frames up to that far apart count as one capture."""
    period_ns = int(1e9 / fps)
    options.setdefault("use_lidar", False)
    return FrameSynchroniser(tolerance_ns=int(period_ns * 0.4), group_window_ns=int(period_ns * 0.45), **options)


def nominal_calibration(height: int, width: int, baseline_mm: float = 100.0) -> dict[str, np.ndarray]:
    """Placeholder calibration for simulated captures (the simulator has no optics): f = width px, principal
    point at the centre, no distortion, R = I, T = (-baseline_mm, 0, 0) mm, image_size (width, height)."""
    K = np.array([[width, 0.0, width / 2], [0.0, width, height / 2], [0.0, 0.0, 1.0]])
    return {"mtx_left": K, "mtx_right": K, "dist_left": np.zeros(5), "dist_right": np.zeros(5), "R": np.eye(3),
            "T": np.array([-baseline_mm, 0.0, 0.0]), "image_size": np.array([width, height])}


def open_viky_rig(left_serial: str = "0", right_serial: str = "1", settings: CameraSettings | None = None,
                  triggers: int | None = None, lidar=None, poll_s: float = 0.05):
    """(ThreadedSource, cameras) over two simulated cameras; closing the source releases them and the
    producer.  `cameras` are the GenICamCamera objects (left first)."""
    settings = settings or viky_settings()
    harvester = make_harvester([viky_cti_path()])
    cameras = []
    try:
        for side, serial in (("left", left_serial), ("right", right_serial)):
            cameras += open_rgbnir_camera(harvester, side, serial, VIKY, settings)
    except BaseException:
        for camera in cameras:
            camera.close()
        harvester.reset()
        raise
    source = ThreadedSource(cameras, lidar, triggers=triggers, poll_s=poll_s, on_close=[harvester.reset])
    return source, cameras


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m acquisition.drivers.viky", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="sequence folder (created; an existing one is continued)")
    parser.add_argument("--frames", type=int, default=20, help="left RGB frames to capture")
    parser.add_argument("--fps", type=float, default=5.0, help="frame rate of the simulated cameras, Hz")
    parser.add_argument("--size", type=int, nargs=2, default=(120, 160), metavar=("H", "W"), help="image size, px")
    parser.add_argument("--serials", nargs=2, default=("0", "1"), metavar=("LEFT", "RIGHT"))
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    args = parser.parse_args(argv)
    return run_command("python -m acquisition.drivers.viky", lambda: _capture(args), debug=args.debug,
                       interrupted=lambda: "frames committed so far are complete; the same command continues")


def _capture(args) -> int:
    height, width = args.size
    source, _ = open_viky_rig(*args.serials, settings=viky_settings(height, width, args.fps), triggers=args.frames)
    try:
        writer = SequenceWriter(args.out, nominal_calibration(height, width), frames_per_file=100)
    except BaseException:
        source.close()
        raise
    with writer:
        report = run_capture(source, host_clock_synchroniser(args.fps), writer)
    (pathlib.Path(args.out) / "capture_report.json").write_text(json.dumps(report.as_dict(), indent=2))
    print(report.status_line(False), file=sys.stderr)
    if report.stopped.startswith("error: "):
        raise OSError(f"capture stopped: {report.stopped[len('error: '):]}")
    print(f"stopped: {report.stopped}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
