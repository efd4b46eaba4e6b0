"""A simulated LiDAR scan of a frame source's scene: its disparity back-projected to points, seen from the LiDAR.

Depth from disparity is Z = fx * B / d (metres, B the baseline in metres).  Points are taken on a grid of
`rows` scan lines, moved from the left camera frame into the LiDAR frame with the inverse of the known
LiDAR-to-camera transform, and perturbed along the ray by range noise.  The IMU reads gravity plus noise.
"""

from __future__ import annotations

import numpy as np

from acquisition.frame_sources import SceneFrame
from acquisition.streams import ImuSample

GRAVITY_M_S2 = 9.80665


def rotation_xyz(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation matrix of successive rotations about x, y, z (radians), R = Rz @ Ry @ Rx."""
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rot_z @ rot_y @ rot_x


def default_lidar_to_camera() -> np.ndarray:
    """4x4 transform (metres) taking LiDAR points (x forward, y left, z up) to the left camera (x right, y down,
    z forward); the LiDAR sits 10 cm above and 6.65 cm right of the left camera, slightly tilted."""
    axes = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # lidar axes -> camera axes
    transform = np.eye(4)
    transform[:3, :3] = rotation_xyz(0.01, -0.02, 0.015) @ axes
    transform[:3, 3] = [0.0665, -0.10, 0.02]  # lidar origin in camera coordinates, metres
    return transform


def scan_points(frame: SceneFrame, lidar_to_camera: np.ndarray, rng: np.random.Generator, rows: int = 16,
                column_step: int = 4, range_noise_m: float = 0.005) -> np.ndarray:
    """(N, 3) float32 points in the LiDAR frame (metres) of the scene seen by the left camera."""
    if rows < 1 or column_step < 1:
        raise ValueError(f"rows and column_step must be at least 1, got {rows}, {column_step}")
    h, w = frame.disparity_left.shape
    v = np.linspace(0.1 * h, 0.9 * h, rows).astype(int)
    u = np.arange(0, w, column_step)
    uu, vv = np.meshgrid(u, v)
    d = frame.disparity_left[vv, uu].astype(np.float64)
    keep = d > 0
    uu, vv, d = uu[keep], vv[keep], d[keep]
    K = frame.K
    z = K[0, 0] * frame.baseline_m / d
    rays = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(z)], axis=1)
    camera_points = rays * z[:, None]
    camera_points *= (1.0 + rng.normal(0.0, range_noise_m, len(z)) / np.linalg.norm(camera_points, axis=1))[:, None]
    camera_to_lidar = np.linalg.inv(lidar_to_camera)
    lidar_points = camera_points @ camera_to_lidar[:3, :3].T + camera_to_lidar[:3, 3]
    return lidar_points.astype(np.float32)


def imu_samples(start_ns: int, end_ns: int, rate_hz: float, rng: np.random.Generator) -> tuple[ImuSample, ...]:
    """IMU readings of a still sensor between start_ns and end_ns (ns): gravity on z plus noise."""
    if rate_hz <= 0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    step = int(1e9 / rate_hz)
    first = -(-start_ns // step) * step
    return tuple(ImuSample(int(t), np.array([0.0, 0.0, GRAVITY_M_S2]) + rng.normal(0, 0.02, 3),
                           rng.normal(0, 0.001, 3)) for t in range(first, end_ns, step))
