"""GenICam / GigE Vision cameras through `harvesters` (GenTL): the JAI FS-1600D as an RGB and a NIR stream.

The FS-1600D is a two-sensor prism camera: one lens, one clock, an RGB (Bayer) and a NIR (mono) sensor, each
delivering its own image stream.  `open_fs1600d` opens both of one camera as two `GenICamStream`s; how the
GenTL producer names the two sensors differs between producers, so each is found by its own search key
(e.g. {"serial_number": ...}; see `harvester.device_info_list`).  Written against harvesters 1.4; not yet run
on the hardware.
"""

from __future__ import annotations

import cv2
import numpy as np

from acquisition.drivers import missing_library
from acquisition.streams import STREAM_NAMES, ImageFrame

# GenICam names a mosaic by its top-left 2x2 block; OpenCV by a block one pixel in, hence the swapped names.
_BAYER_TO_RGB = {"BayerRG8": cv2.COLOR_BayerBG2RGB, "BayerGB8": cv2.COLOR_BayerGR2RGB,
                 "BayerGR8": cv2.COLOR_BayerGB2RGB, "BayerBG8": cv2.COLOR_BayerRG2RGB}


def make_harvester(cti_files: list[str]):
    """A Harvester with the given GenTL producers loaded and devices enumerated."""
    try:
        from harvesters.core import Harvester
    except ImportError as error:
        raise missing_library("harvesters", "GenICam cameras") from error
    harvester = Harvester()
    for path in cti_files:
        harvester.add_file(path)
    harvester.update()
    return harvester


def to_image(stream: str, data: np.ndarray, height: int, width: int, pixel_format: str) -> np.ndarray:
    """A buffer's pixels as (H, W, 3) RGB uint8 (RGB streams) or (H, W) uint8 (NIR); 16-bit data keeps 8 MSBs."""
    pixels = np.asarray(data)
    if pixels.dtype == np.uint16:
        pixels = (pixels >> 8).astype(np.uint8)
    if stream.startswith("rgb"):
        if pixel_format in _BAYER_TO_RGB:
            return cv2.cvtColor(pixels.reshape(height, width), _BAYER_TO_RGB[pixel_format])
        if pixel_format == "RGB8":
            return pixels.reshape(height, width, 3).copy()
        if pixel_format == "BGR8":
            return pixels.reshape(height, width, 3)[..., ::-1].copy()
        raise ValueError(f"pixel_format {pixel_format!r} is not an RGB or Bayer 8-bit format for {stream}")
    if pixel_format not in ("Mono8", "Mono10", "Mono12", "Mono16"):
        raise ValueError(f"pixel_format {pixel_format!r} is not a mono format for {stream}")
    return pixels.reshape(height, width).copy()


class GenICamStream:
    """One sensor of a GenICam camera as an ImageStream.  acquirer: a harvesters ImageAcquirer (or alike)."""

    def __init__(self, name: str, acquirer, hardware_trigger: str | None = "Line0"):
        if name not in STREAM_NAMES:
            raise ValueError(f"name must be one of {STREAM_NAMES}, got {name!r}")
        self.name = name
        self.acquirer = acquirer
        self.hardware_trigger = hardware_trigger
        self._exposure_us = float("nan")
        self._gain_db = float("nan")

    @property
    def _nodes(self):
        return self.acquirer.remote_device.node_map

    def start(self) -> None:
        nodes = self._nodes
        if self.hardware_trigger is not None:  # both cameras fire on one external trigger line
            nodes.TriggerMode.value = "On"
            nodes.TriggerSource.value = self.hardware_trigger
        self.refresh_settings()
        self.acquirer.start()

    def stop(self) -> None:
        self.acquirer.stop()

    def refresh_settings(self) -> None:
        """Re-read exposure (us) and gain (dB) from the camera (done at start; call after changing them)."""
        self._exposure_us = float(self._nodes.ExposureTime.value)
        self._gain_db = float(self._nodes.Gain.value)

    def software_trigger(self) -> None:
        self._nodes.TriggerSoftware.execute()

    def read(self, timeout_s: float) -> ImageFrame | None:
        try:
            buffer = self.acquirer.fetch(timeout=timeout_s)
        except Exception as error:  # harvesters raises its own TimeoutException
            if type(error).__name__ in ("TimeoutException", "TimeoutError"):
                return None
            raise
        with buffer:
            component = buffer.payload.components[0]
            image = to_image(self.name, component.data, component.height, component.width,
                             str(self._nodes.PixelFormat.value))
            return ImageFrame(self.name, int(buffer.timestamp_ns), image, self._exposure_us, self._gain_db,
                              frame_number=int(getattr(buffer, "frame_id", -1)))


def open_fs1600d(harvester, side: str, rgb_key: dict, nir_key: dict,
                 hardware_trigger: str | None = "Line0") -> tuple[GenICamStream, GenICamStream]:
    """The RGB and NIR streams of one FS-1600D; side is "left" or "right"."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    rgb = GenICamStream(f"rgb_{side}", harvester.create(rgb_key), hardware_trigger)
    nir = GenICamStream(f"nir_{side}", harvester.create(nir_key), hardware_trigger)
    return rgb, nir
