"""Synthetic checkerboard views with known camera pose, for testing and rehearsing calibration.

The board lies in its own z = 0 plane (millimetres); inner corner (i, j) sits at (i, j) * square_mm.  A view is
rendered exactly by warping a high-resolution board texture with the homography K [r1 r2 t] (pinhole, no
distortion), then lightly blurred and noised like a real image.
"""

from __future__ import annotations

import cv2
import numpy as np


def checkerboard_points(pattern_size: tuple[int, int], square_mm: float) -> np.ndarray:
    """(cols * rows, 3) float32 inner-corner positions (mm) in OpenCV's detection order (row by row)."""
    cols, rows = pattern_size
    if cols < 2 or rows < 2:
        raise ValueError(f"pattern_size must be at least (2, 2) inner corners, got {pattern_size}")
    if square_mm <= 0:
        raise ValueError(f"square_mm must be positive, got {square_mm}")
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float32) * square_mm
    return np.hstack([grid, np.zeros((len(grid), 1), np.float32)])


def render_checkerboard(K: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, image_size: tuple[int, int],
                        pattern_size: tuple[int, int] = (9, 6), square_mm: float = 25.0,
                        rng: np.random.Generator | None = None, texture_px_per_mm: float = 8.0,
                        supersample: int = 4) -> np.ndarray:
    """(h, w) uint8 view of the board seen by a camera with intrinsics K at pose (rvec, tvec mm: board->camera).

    image_size is (width, height).  rng adds sensor noise (none when None)."""
    if supersample < 1:
        raise ValueError(f"supersample must be at least 1, got {supersample}")
    cols, rows = pattern_size
    margin_mm = square_mm  # a white border one square wide around the squares
    extent_x, extent_y = (cols + 1) * square_mm + 2 * margin_mm, (rows + 1) * square_mm + 2 * margin_mm
    ppm = texture_px_per_mm
    texture = np.full((int(extent_y * ppm), int(extent_x * ppm)), 235, np.uint8)
    for a in range(cols + 1):
        for b in range(rows + 1):
            if (a + b) % 2 == 0:
                x0, y0 = (margin_mm + a * square_mm) * ppm, (margin_mm + b * square_mm) * ppm
                texture[int(round(y0)):int(round(y0 + square_mm * ppm)),
                        int(round(x0)):int(round(x0 + square_mm * ppm))] = 20
    # texture pixel -> board mm (origin at the first inner corner, one square plus the margin inside)
    offset = margin_mm + square_mm
    board_from_texture = np.array([[1 / ppm, 0, -offset + 0.5 / ppm], [0, 1 / ppm, -offset + 0.5 / ppm], [0, 0, 1]])
    rotation, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
    image_from_board = np.asarray(K, np.float64) @ np.column_stack([rotation[:, 0], rotation[:, 1],
                                                                    np.asarray(tvec, np.float64).ravel()])
    # Render at `supersample` times the resolution, then average down: sharp edges without aliasing.
    s = supersample
    upscale = np.array([[s, 0, (s - 1) / 2], [0, s, (s - 1) / 2], [0, 0, 1]])
    homography = upscale @ image_from_board @ board_from_texture
    width, height = image_size
    fine = cv2.warpPerspective(texture, homography, (width * s, height * s), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=110)
    view = cv2.resize(fine, (width, height), interpolation=cv2.INTER_AREA)
    view = cv2.GaussianBlur(view, (3, 3), 0.6)
    if rng is not None:
        view = np.clip(view + rng.normal(0, 2.0, view.shape), 0, 255).astype(np.uint8)
    return view
