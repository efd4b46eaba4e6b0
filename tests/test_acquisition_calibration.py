"""Calibration recovers synthetic ground truth: stereo K, R, T from rendered checkerboards; LiDAR pose by PnP."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from acquisition.calibration import (calibrate_stereo, find_checkerboard, lidar_to_camera_extrinsics,
                                     rectification_maps)
from acquisition.checkerboard import checkerboard_points, render_checkerboard
from acquisition.simulated_lidar import default_lidar_to_camera, rotation_xyz

SIZE = (640, 480)
PATTERN, SQUARE_MM = (9, 6), 25.0
K_LEFT = np.array([[610.0, 0, 322.0], [0, 612.0, 236.0], [0, 0, 1]])
K_RIGHT = np.array([[600.0, 0, 318.0], [0, 601.0, 243.0], [0, 0, 1]])
R_TRUE = rotation_xyz(0.01, -0.02, 0.005)
T_TRUE = np.array([-133.0, 0.8, -1.5])


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(cv2.Rodrigues(a @ b.T)[0])))


@pytest.fixture(scope="module")
def views():
    rng = np.random.default_rng(0)
    lefts, rights = [], []
    centre = np.array([(PATTERN[0] - 1) * SQUARE_MM / 2, (PATTERN[1] - 1) * SQUARE_MM / 2, 0])
    for _ in range(14):
        board_rot = rotation_xyz(*rng.uniform(-0.45, 0.45, 2), rng.uniform(-0.3, 0.3))
        position = np.array([rng.uniform(-60, 60) + 66, rng.uniform(-40, 40), rng.uniform(450, 750)])
        t_left = position - board_rot @ centre
        r_left = cv2.Rodrigues(board_rot)[0]
        r_right = cv2.Rodrigues(R_TRUE @ board_rot)[0]
        t_right = R_TRUE @ t_left + T_TRUE
        lefts.append(render_checkerboard(K_LEFT, r_left, t_left, SIZE, PATTERN, SQUARE_MM, rng))
        rights.append(render_checkerboard(K_RIGHT, r_right, t_right, SIZE, PATTERN, SQUARE_MM, rng))
    return lefts, rights


def test_rendered_corners_are_where_the_projection_puts_them():
    rvec, tvec = np.array([0.2, -0.1, 0.05]), np.array([-80.0, -50.0, 600.0])
    view = render_checkerboard(K_LEFT, rvec, tvec, SIZE, PATTERN, SQUARE_MM)
    expected, _ = cv2.projectPoints(checkerboard_points(PATTERN, SQUARE_MM), rvec, tvec, K_LEFT, None)
    found = find_checkerboard(view, PATTERN)
    assert found is not None
    assert np.max(np.linalg.norm(found - expected.reshape(-1, 2), axis=1)) < 0.15


def test_stereo_calibration_recovers_k_r_t(views):
    calib = calibrate_stereo(*views, PATTERN, SQUARE_MM)
    for K, K_true in ((calib.mtx_left, K_LEFT), (calib.mtx_right, K_RIGHT)):
        assert np.allclose(np.diag(K)[:2], np.diag(K_true)[:2], rtol=0.005)
        assert np.allclose(K[:2, 2], K_true[:2, 2], atol=2.0)
    assert angle_deg(calib.R, R_TRUE) < 0.1
    assert np.linalg.norm(calib.T - T_TRUE) < 1.0
    assert calib.baseline_mm == pytest.approx(np.linalg.norm(T_TRUE), abs=0.7)
    assert 0 < calib.rms_stereo_px < 0.3 and calib.rms_left_px < 0.3
    attrs = calib.to_attrs()
    assert attrs["T"].shape == (3,) and tuple(attrs["image_size"]) == SIZE


def test_rectification_aligns_rows(views):
    calib = calibrate_stereo(*views, PATTERN, SQUARE_MM)
    rect = rectification_maps(calib)
    left, right = rect.rectify(views[0][3], views[1][3])
    corners_left, corners_right = find_checkerboard(left, PATTERN), find_checkerboard(right, PATTERN)
    assert corners_left is not None and corners_right is not None
    assert np.max(np.abs(corners_left[:, 1] - corners_right[:, 1])) < 0.5
    assert np.all(corners_left[:, 0] - corners_right[:, 0] > 0)  # positive disparity
    assert rect.Q.shape == (4, 4) and abs(1.0 / rect.Q[3, 2]) == pytest.approx(np.linalg.norm(calib.T), rel=0.01)


def test_pnp_ransac_recovers_lidar_to_camera_with_outliers():
    rng = np.random.default_rng(1)
    truth = default_lidar_to_camera()
    n = 300
    # points in front of the camera, expressed in the LiDAR frame
    camera_points = np.column_stack([rng.uniform(-4, 4, n), rng.uniform(-2, 2, n), rng.uniform(3, 25, n)])
    inverse = np.linalg.inv(truth)
    lidar_points = camera_points @ inverse[:3, :3].T + inverse[:3, 3]
    pixels, _ = cv2.projectPoints(lidar_points, cv2.Rodrigues(truth[:3, :3])[0], truth[:3, 3], K_LEFT, None)
    pixels = pixels.reshape(-1, 2) + rng.normal(0, 0.5, (n, 2))
    outliers = rng.random(n) < 0.3
    pixels[outliers] = rng.uniform([0, 0], SIZE, (outliers.sum(), 2))
    result = lidar_to_camera_extrinsics(lidar_points, pixels, K_LEFT)
    assert angle_deg(result.lidar_to_camera[:3, :3], truth[:3, :3]) < 0.2
    assert np.linalg.norm(result.lidar_to_camera[:3, 3] - truth[:3, 3]) < 0.02
    assert result.inliers[~outliers].mean() > 0.97 and result.inliers[outliers].mean() < 0.05
    assert result.rms_px < 1.0


def test_bad_calibration_inputs_name_the_argument():
    with pytest.raises(ValueError, match="object_points"):
        calibrate_stereo([np.zeros((48, 64), np.uint8)] * 3, [np.zeros((48, 64), np.uint8)] * 3, PATTERN, SQUARE_MM)
    with pytest.raises(ValueError, match="points_m"):
        lidar_to_camera_extrinsics(np.zeros((4, 3)), np.zeros((4, 2)), K_LEFT)
    with pytest.raises(ValueError, match="pattern_size"):
        checkerboard_points((1, 5), 10.0)
