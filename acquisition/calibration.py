"""Calibration with OpenCV: stereo checkerboard calibration, rectification maps, LiDAR-to-camera extrinsics.

Stereo: each camera is calibrated on its own (intrinsics K and distortion), then the pair with the intrinsics
fixed, giving R, T (mm) that take left-camera points to the right camera, X_r = R X_l + T, and RMS reprojection
errors (px).  LiDAR: from LiDAR points (m) and the pixels where they appear (e.g. board corners or reflective
targets picked in the image), PnP with RANSAC rejects outliers, then Levenberg-Marquardt refines on the inliers.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import cv2
import numpy as np

from acquisition.checkerboard import checkerboard_points
from rgbnir_jax.data.rectify import Rectification


@dataclasses.dataclass(frozen=True)
class StereoCalibration:
    """Intrinsics (3x3 px), distortion (OpenCV 5-vector), R (3x3), T (3, mm), image_size (width, height), RMS
    reprojection errors (px) of each camera and of the pair."""

    mtx_left: np.ndarray
    dist_left: np.ndarray
    mtx_right: np.ndarray
    dist_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    image_size: tuple[int, int]
    rms_left_px: float
    rms_right_px: float
    rms_stereo_px: float

    @property
    def baseline_mm(self) -> float:
        return float(np.linalg.norm(self.T))

    def to_attrs(self) -> dict[str, np.ndarray]:
        """Attributes of the dataset's `calibration` group."""
        return {"mtx_left": self.mtx_left, "mtx_right": self.mtx_right, "dist_left": self.dist_left,
                "dist_right": self.dist_right, "R": self.R, "T": self.T, "image_size": np.array(self.image_size),
                "reprojection_error": np.array([self.rms_left_px, self.rms_right_px, self.rms_stereo_px])}


def find_checkerboard(image: np.ndarray, pattern_size: tuple[int, int]) -> np.ndarray | None:
    """(cols * rows, 2) float32 sub-pixel inner corners of a checkerboard in an 8-bit image, or None."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    found, corners = cv2.findChessboardCorners(gray, pattern_size,
                                               flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)
    return corners.reshape(-1, 2)


def calibrate_stereo(left_images: Sequence[np.ndarray], right_images: Sequence[np.ndarray],
                     pattern_size: tuple[int, int], square_mm: float,
                     flags: int = cv2.CALIB_FIX_K3) -> StereoCalibration:
    """Calibrate from image pairs of a checkerboard (pairs where either view misses the board are skipped)."""
    if len(left_images) != len(right_images):
        raise ValueError(f"left_images and right_images differ in length: {len(left_images)} vs {len(right_images)}")
    board = checkerboard_points(pattern_size, square_mm)
    objects, lefts, rights = [], [], []
    for left, right in zip(left_images, right_images):
        corners_left, corners_right = find_checkerboard(left, pattern_size), find_checkerboard(right, pattern_size)
        if corners_left is not None and corners_right is not None:
            objects.append(board)
            lefts.append(corners_left)
            rights.append(corners_right)
    height, width = np.asarray(left_images[0]).shape[:2]
    return calibrate_stereo_points(objects, lefts, rights, (width, height), flags)


def calibrate_stereo_points(object_points: Sequence[np.ndarray], left_points: Sequence[np.ndarray],
                            right_points: Sequence[np.ndarray], image_size: tuple[int, int],
                            flags: int = cv2.CALIB_FIX_K3) -> StereoCalibration:
    """Calibrate from corresponding board points (mm) and their pixels in both cameras; image_size (w, h)."""
    if len(object_points) < 3:
        raise ValueError(f"object_points: need at least 3 views with the board in both cameras, got {len(object_points)}")
    objects = [np.asarray(o, np.float32).reshape(-1, 1, 3) for o in object_points]
    lefts = [np.asarray(p, np.float32).reshape(-1, 1, 2) for p in left_points]
    rights = [np.asarray(p, np.float32).reshape(-1, 1, 2) for p in right_points]
    size = tuple(int(v) for v in image_size)
    rms_left, K_left, d_left, _, _ = cv2.calibrateCamera(objects, lefts, size, None, None, flags=flags)
    rms_right, K_right, d_right, _, _ = cv2.calibrateCamera(objects, rights, size, None, None, flags=flags)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-6)
    rms, K_left, d_left, K_right, d_right, R, T, _, _ = cv2.stereoCalibrate(
        objects, lefts, rights, K_left, d_left, K_right, d_right, size, criteria=criteria,
        flags=cv2.CALIB_FIX_INTRINSIC)
    return StereoCalibration(K_left, d_left.ravel(), K_right, d_right.ravel(), R, T.ravel(), size,
                             float(rms_left), float(rms_right), float(rms))


def rectification_maps(calibration: StereoCalibration, alpha: float = 0.0) -> Rectification:
    """Rectification of a calibrated pair (rows aligned, principal points equal); alpha 0 crops to valid pixels."""
    c = calibration
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(c.mtx_left, c.dist_left, c.mtx_right, c.dist_right, c.image_size,
                                                c.R, c.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha)
    maps_left = cv2.initUndistortRectifyMap(c.mtx_left, c.dist_left, R1, P1, c.image_size, cv2.CV_32FC1)
    maps_right = cv2.initUndistortRectifyMap(c.mtx_right, c.dist_right, R2, P2, c.image_size, cv2.CV_32FC1)
    return Rectification(R1, R2, P1, P2, maps_left, maps_right, "calibration", Q)


@dataclasses.dataclass(frozen=True)
class LidarExtrinsics:
    """lidar_to_camera: 4x4 (metres) taking LiDAR points into the camera; inliers: (N,) bool; rms_px on inliers."""

    lidar_to_camera: np.ndarray
    inliers: np.ndarray
    rms_px: float


def lidar_to_camera_extrinsics(points_m: np.ndarray, pixels: np.ndarray, K: np.ndarray,
                               dist: np.ndarray | None = None, reprojection_px: float = 3.0,
                               iterations: int = 2000, seed: int = 0) -> LidarExtrinsics:
    """Pose of the LiDAR in the camera from (N, 3) LiDAR points (m) and their (N, 2) pixels, robust to outliers."""
    points = np.asarray(points_m, np.float64).reshape(-1, 3)
    pixels = np.asarray(pixels, np.float64).reshape(-1, 2)
    if len(points) != len(pixels):
        raise ValueError(f"points_m and pixels differ in length: {len(points)} vs {len(pixels)}")
    if len(points) < 6:
        raise ValueError(f"points_m: need at least 6 correspondences, got {len(points)}")
    dist = np.zeros(5) if dist is None else np.asarray(dist, np.float64)
    cv2.setRNGSeed(seed)
    ok, rvec, tvec, inlier_index = cv2.solvePnPRansac(points, pixels, K, dist, iterationsCount=iterations,
                                                      reprojectionError=reprojection_px, confidence=0.999,
                                                      flags=cv2.SOLVEPNP_EPNP)
    if not ok or inlier_index is None or len(inlier_index) < 6:
        raise ValueError("points_m/pixels: PnP found no consistent pose (too many outliers?)")
    inliers = np.zeros(len(points), bool)
    inliers[inlier_index.ravel()] = True
    rvec, tvec = cv2.solvePnPRefineLM(points[inliers], pixels[inliers], K, dist, rvec, tvec)
    projected, _ = cv2.projectPoints(points, rvec, tvec, K, dist)
    error = np.linalg.norm(projected.reshape(-1, 2) - pixels, axis=1)
    inliers = error <= reprojection_px  # re-judged with the refined pose
    transform = np.eye(4)
    transform[:3, :3] = cv2.Rodrigues(rvec)[0]
    transform[:3, 3] = tvec.ravel()
    return LidarExtrinsics(transform, inliers, float(np.sqrt(np.mean(error[inliers] ** 2))))
