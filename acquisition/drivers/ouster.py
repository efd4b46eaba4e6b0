"""The Ouster OS1 LiDAR through `ouster-sdk`: full scans as points (m) with the IMU samples of each rotation.

`OusterLidar.connect(host)` opens the sensor (ouster-sdk 0.11's `ouster.sdk.client` API; not yet run on the
hardware).  `scan_from_xyz` is the conversion core: a scan's XYZ image and column timestamps to a LidarScan.
"""

from __future__ import annotations

import queue
import threading

import numpy as np

from acquisition.drivers import missing_library
from acquisition.streams import ImuSample, LidarScan


def scan_from_xyz(xyz: np.ndarray, column_timestamps_ns: np.ndarray, imu: tuple[ImuSample, ...] = (),
                  min_range_m: float = 0.3) -> LidarScan:
    """(H, W, 3) XYZ in metres and (W,) column times (ns) -> LidarScan stamped at the middle valid column."""
    xyz = np.asarray(xyz, np.float32)
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise ValueError(f"xyz must have shape (H, W, 3), got {xyz.shape}")
    stamps = np.asarray(column_timestamps_ns, np.int64)
    if stamps.shape != (xyz.shape[1],):
        raise ValueError(f"column_timestamps_ns must have shape ({xyz.shape[1]},), got {stamps.shape}")
    points = xyz.reshape(-1, 3)
    points = points[np.linalg.norm(points, axis=1) >= min_range_m]  # no return reads as the origin
    valid = stamps[stamps > 0]
    middle = int(valid[len(valid) // 2]) if len(valid) else 0
    return LidarScan(middle, points, imu)


class OusterLidar:
    """A LidarStream over an ouster-sdk sensor; scans are gathered in a thread into a bounded queue."""

    def __init__(self, scans, xyz_lut, imu_reader=None, max_queue: int = 4):
        self._scans, self._lut, self._imu_reader = scans, xyz_lut, imu_reader
        self._queue: queue.Queue = queue.Queue(maxsize=max_queue)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ouster", daemon=True)
        self.dropped = 0

    @classmethod
    def connect(cls, host: str) -> "OusterLidar":
        try:
            from ouster.sdk import client
        except ImportError as error:
            raise missing_library("ouster-sdk", "Ouster LiDARs") from error
        sensor = client.Sensor(host)
        return cls(client.Scans(sensor), client.XYZLut(sensor.metadata))

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def read(self, timeout_s: float) -> LidarScan | None:
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def _run(self) -> None:
        for scan in self._scans:
            if self._stop.is_set():
                return
            imu = tuple(self._imu_reader()) if self._imu_reader is not None else ()
            item = scan_from_xyz(self._lut(scan), scan.timestamp, imu)
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                self.dropped += 1
