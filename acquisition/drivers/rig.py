"""The real rig: two FS-1600D cameras (four streams) on one hardware trigger and an Ouster OS1."""

from __future__ import annotations

import numpy as np

from acquisition.drivers.genicam import make_harvester, open_fs1600d
from acquisition.drivers.ouster import OusterLidar
from acquisition.drivers.threaded import ThreadedSource


def load_calibration(path: str) -> dict[str, np.ndarray]:
    """Calibration attributes from an .npz written with `np.savez(path, **StereoCalibration.to_attrs())`."""
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def hardware_rig(cti: str, left_serial: str, right_serial: str, ouster_host: str, calibration_path: str,
                 triggers: int | None = None) -> tuple[ThreadedSource, dict[str, np.ndarray]]:
    """Event source and calibration of the hardware rig.  Each camera's NIR sensor is looked up with the
    serial number suffixed "-NIR"; adapt the search keys to your GenTL producer's device list."""
    harvester = make_harvester([cti])
    streams = []
    for side, serial in (("left", left_serial), ("right", right_serial)):
        streams += open_fs1600d(harvester, side, {"serial_number": serial}, {"serial_number": f"{serial}-NIR"})
    return ThreadedSource(streams, OusterLidar.connect(ouster_host), triggers=triggers), load_calibration(calibration_path)
