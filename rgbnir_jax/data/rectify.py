"""Rectification of the released dataset's raw (`*_distorted.png`) frames, as the release's
`dataloader/inputs.py` does it, and the rectified camera the LiDAR points are projected with.

Some archives of the released dataset hold only `rgb/left_distorted.png`, ... (raw captures, the README says
they "need to be undistorted").  The release rectifies them with

    R1, R2, P1, P2, ... = cv2.stereoRectify(K1, dist1, K2, dist2, (720, 540), R, -T)
    map = cv2.initUndistortRectifyMap(K, dist, R_i, P_i, (720, 540), CV_32FC1)
    image = cv2.remap(image.astype(float32), *map, INTER_LINEAR)

(default flags, so `CALIB_ZERO_DISPARITY`: the two principal points coincide), the left map for `rgb/left`
and `nir/left`, the right map for the right images.  Choices made here (value, source):

- intrinsics: the HDF5 file's `mtx_left`, `dist_left`, `mtx_right`, `dist_right` when it has all four, else the
  release's published values for its rig (`RELEASE_INTRINSICS`, from `dataloader/inputs.py`; the release
  always uses these, and the released files' `calibration` group lists no `dist_right`);
- `R`, `T`: the frame's own HDF5 `calibration` attributes, `T` negated (release: the same attributes, read from
  one fixed sequence's file);
- image size: the frame's (width, height), which must be (720, 540) with the published intrinsics;
- the remap is computed in float32 (as the release) and rounded to uint8 (the reader's contract);
- the rectified camera: `P1[:3, :3]` for the left view, LiDAR points rotated by `R1` first.  The release
  projects with the unrectified `mtx_left` onto the rectified images, which puts the points off their pixels
  by up to the distortion; this departs from it (see `data/README.md`).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

__all__ = ["RELEASE_INTRINSICS", "RELEASE_IMAGE_SIZE", "Rectification", "stereo_rectification", "remap",
           "has_own_intrinsics"]

RELEASE_IMAGE_SIZE = (720, 540)  # (width, height), release `dataloader/inputs.py`

# The release's published intrinsics and OpenCV distortion (k1, k2, p1, p2, k3) of its rig
# (`dataloader/inputs.py`, `get_valid_input_from_path`), pixels of the 720x540 images.
RELEASE_INTRINSICS = {
    "mtx_left": np.array([[885.0251763218129, 0.0, 365.99494891917567],
                          [0.0, 885.6902347857052, 280.8226273769081], [0.0, 0.0, 1.0]]),
    "dist_left": np.array([-0.12932803350642905, 0.14596345071537353, 0.00022378334058335,
                           0.0007839950632442408, -0.13988730265018726]),
    "mtx_right": np.array([[885.1874714356616, 0.0, 365.29017354396206],
                           [0.0, 885.4923166475501, 273.8090452919349], [0.0, 0.0, 1.0]]),
    "dist_right": np.array([-0.1391030383143629, 0.2077821794527266, 0.00028205889437537515,
                            0.0005763560759438774, -0.23620181699687776]),
}
_OWN_KEYS = ("mtx_left", "dist_left", "mtx_right", "dist_right")


def has_own_intrinsics(calibration: dict) -> bool:
    """Whether an HDF5 `calibration` group has both cameras' intrinsics and distortion."""
    return all(k in calibration for k in _OWN_KEYS)


@dataclasses.dataclass(frozen=True)
class Rectification:
    """A rectified stereo pair: rotations R1, R2 (3x3), projections P1, P2 (3x4, px), the remap tables
    (x, y float32 (H, W) each), where the intrinsics came from ("hdf5", "release", or "calibration" for the
    rig's own, `acquisition.calibration.rectification_maps`) and, where computed, OpenCV's 4x4
    disparity-to-depth matrix Q."""

    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    maps_left: tuple[np.ndarray, np.ndarray]
    maps_right: tuple[np.ndarray, np.ndarray]
    intrinsics: str
    Q: np.ndarray | None = None

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rectified (left, right) of a raw uint8 pair (`remap`)."""
        return remap(left, self.maps_left), remap(right, self.maps_right)

    def projection_calibration(self, T) -> dict:
        """`calibration` for `lidar.project_lidar` in the rectified left view: `mtx_left` = P1[:3, :3],
        `mtx_right` = P2[:3, :3], `T` (mm) unchanged (the rectified baseline has the same length)."""
        return {"mtx_left": self.P1[:3, :3].copy(), "mtx_right": self.P2[:3, :3].copy(),
                "T": np.asarray(T, np.float64).reshape(3)}

    def lidar_to_rectified(self, lidar_to_camera: np.ndarray) -> np.ndarray:
        """4x4 LiDAR-mm -> rectified-left-camera-mm: `R1` after the LiDAR-to-left-camera matrix."""
        rot = np.eye(4)
        rot[:3, :3] = self.R1
        return rot @ np.asarray(lidar_to_camera, np.float64)


def stereo_rectification(calibration: dict, image_size: tuple[int, int]) -> Rectification:
    """Rectify a pair as the release does (module doc).

    Args:
      calibration: the HDF5 `calibration` attributes; needs `R` (3x3) and `T` (3, mm); intrinsics are taken
        from it when it has `mtx_left`, `dist_left`, `mtx_right` and `dist_right`, else `RELEASE_INTRINSICS`.
      image_size: (width, height) of the frame's images, px.
    Raises:
      ValueError: naming the missing attribute, or the image size when the published intrinsics (720x540)
        would be used on another size.
    """
    for key in ("R", "T"):
        if key not in calibration:
            raise ValueError(f"calibration has no {key!r} (needed to rectify *_distorted images)")
    size = (int(image_size[0]), int(image_size[1]))
    if has_own_intrinsics(calibration):
        source, intr = "hdf5", {k: np.asarray(calibration[k], np.float64) for k in _OWN_KEYS}
    else:
        source, intr = "release", RELEASE_INTRINSICS
        if size != RELEASE_IMAGE_SIZE:
            raise ValueError(f"image size {size} is not the release's {RELEASE_IMAGE_SIZE}, and the calibration "
                             f"has no {[k for k in _OWN_KEYS if k not in calibration]} of its own")
    k1, d1 = intr["mtx_left"].reshape(3, 3), intr["dist_left"].reshape(1, -1)
    k2, d2 = intr["mtx_right"].reshape(3, 3), intr["dist_right"].reshape(1, -1)
    R = np.asarray(calibration["R"], np.float64).reshape(3, 3)
    T = -np.asarray(calibration["T"], np.float64).reshape(3, 1)  # the release negates T
    R1, R2, P1, P2, *_ = cv2.stereoRectify(k1, d1, k2, d2, size, R, T)
    maps_left = cv2.initUndistortRectifyMap(k1, d1, R1, P1, size, cv2.CV_32FC1)
    maps_right = cv2.initUndistortRectifyMap(k2, d2, R2, P2, size, cv2.CV_32FC1)
    return Rectification(R1, R2, P1, P2, maps_left, maps_right, source)


def remap(image: np.ndarray, maps: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Bilinear remap of an (H, W, C) uint8 image in float32 (as the release), rounded back to uint8."""
    img = np.asarray(image)
    out = cv2.remap(img.astype(np.float32), maps[0], maps[1], cv2.INTER_LINEAR)
    out = out.reshape(out.shape[:2] + img.shape[2:])
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
