"""Right-view disparity from the left one, for data (SceneFlow) that ships only the left map.

A left pixel `(x, y)` with disparity `d` appears in the right view at `x - d`.  Each left pixel is splatted to
the two right pixels around `x - d` and a z-buffer keeps the largest disparity (the nearest surface), so
occluded background does not overwrite foreground.  Right pixels that no left pixel reaches are the
disocclusions beside foreground objects: they see background, so they take the *smaller* of the nearest valid
disparities to their left and right on the same row.
"""

from __future__ import annotations

import numpy as np

__all__ = ["right_disparity_from_left", "fill_row_holes_with_background"]


def fill_row_holes_with_background(disp: np.ndarray, valid: np.ndarray, extra: np.ndarray | None = None):
    """Fill invalid pixels of `disp` (H, W) with the smaller of the nearest valid values on the row.

    `extra` (H, W), if given, is filled from the same chosen neighbour.  Rows with no valid pixel stay NaN.
    Returns `(filled, extra_filled)`.
    """
    h, w = disp.shape
    cols = np.broadcast_to(np.arange(w), (h, w))
    left_idx = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right_idx = np.minimum.accumulate(np.where(valid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    left_val = np.where(left_idx >= 0, disp[rows, np.clip(left_idx, 0, w - 1)], np.inf)
    right_val = np.where(right_idx < w, disp[rows, np.clip(right_idx, 0, w - 1)], np.inf)
    take_left = left_val <= right_val
    src = np.where(take_left, np.clip(left_idx, 0, w - 1), np.clip(right_idx, 0, w - 1))
    chosen = np.minimum(left_val, right_val)
    filled = np.where(valid, disp, np.where(np.isfinite(chosen), chosen, np.nan)).astype(np.float32)
    extra_filled = None
    if extra is not None:
        extra_filled = np.where(valid, extra, extra[rows, src])
    return filled, extra_filled


def right_disparity_from_left(disp_left: np.ndarray, material_left: np.ndarray | None = None):
    """Right-view disparity (H, W) float32 (and material, if given) from the left disparity (H, W), pixels.

    Returns `(disparity_right, material_right)`; `material_right` is None when `material_left` is None.
    Non-finite or non-positive left disparities are ignored.
    """
    disp = np.asarray(disp_left, dtype=np.float32)
    if disp.ndim != 2:
        raise ValueError(f"disp_left must be (H, W), got shape {disp.shape}")
    h, w = disp.shape
    ys, xs = np.nonzero(np.isfinite(disp) & (disp > 0))
    d = disp[ys, xs]
    target = xs - d
    out = np.full(h * w, -np.inf, dtype=np.float32)
    flat_src, flat_dst = [], []
    for tx in (np.floor(target), np.ceil(target)):
        tx = tx.astype(np.int64)
        ok = (tx >= 0) & (tx < w)
        dst = ys[ok] * w + tx[ok]
        np.maximum.at(out, dst, d[ok])  # z-buffer: the nearest surface wins
        flat_src.append(ys[ok] * w + xs[ok])
        flat_dst.append(dst)
    valid = np.isfinite(out)
    material_right = None
    if material_left is not None:
        mat = np.asarray(material_left).reshape(-1)
        mat_out = np.zeros(h * w, dtype=np.int32)
        src, dst = np.concatenate(flat_src), np.concatenate(flat_dst)
        winner = disp.reshape(-1)[src] == out[dst]
        mat_out[dst[winner]] = mat[src[winner]]
        material_right = mat_out.reshape(h, w)
    out = np.where(valid, out, np.nan).reshape(h, w)
    filled, material_right = fill_row_holes_with_background(out, valid.reshape(h, w), material_right)
    return filled, material_right
