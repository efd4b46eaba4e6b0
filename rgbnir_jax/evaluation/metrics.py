"""Stereo metrics as pure numpy functions: disparity errors against dense ground truth, depth errors at LiDAR points.

Every metric is computed from additive per-frame statistics (`disparity_stats`, `depth_stats`: counts and sums),
so frames pool exactly: `finish_*(pool_stats([a, b]))` equals the metric of both frames' pixels together (the
RMSE is the root of the pooled mean square, not a mean of per-frame RMSEs).  This is what lets the runner store
one small record per frame and method and resume an interrupted evaluation without changing the result.

Disparity (pixels, left view): MAE, RMSE, and the share of valid pixels with |d - d*| < 1, 3, 5 px.
Depth (metres): z = fx * B / d (fx in px, B in metres) for the prediction sampled at each LiDAR point's pixel
and for the point's own disparity; MAE, RMSE, and delta_k = share of points with max(z / z*, z* / z) < 1.25^k
(k = 1, 2, 3), the thresholds the paper's depth tables use.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np

DISPARITY_THRESHOLDS_PX = (1.0, 3.0, 5.0)
DELTA_BASE = 1.25

DISPARITY_KEYS = ("n", "sum_abs", "sum_sq", "n_lt1", "n_lt3", "n_lt5")
DEPTH_KEYS = ("n", "sum_abs", "sum_sq", "n_d1", "n_d2", "n_d3")

DISPARITY_METRICS = ("disp_mae", "disp_rmse", "disp_lt1", "disp_lt3", "disp_lt5")
DEPTH_METRICS = ("depth_mae", "depth_rmse", "delta1", "delta2", "delta3")


def _map(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be an (H, W) disparity map, got shape {arr.shape}")
    return arr


def valid_disparity_mask(gt, valid=None, max_disparity: float | None = None) -> np.ndarray:
    """(H, W) bool: finite, positive ground truth, inside `valid` (when given) and below `max_disparity`."""
    gt = _map(gt, "gt")
    mask = np.isfinite(gt) & (gt > 0)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != gt.shape:
            raise ValueError(f"valid must have the ground truth's shape {gt.shape}, got {valid.shape}")
        mask &= valid
    if max_disparity is not None:
        mask &= gt < max_disparity
    return mask


def disparity_stats(pred, gt, valid=None, max_disparity: float | None = None) -> dict:
    """Additive statistics of |pred - gt| over the valid pixels of one frame.

    Args:
      pred: (H, W) predicted disparity, pixels (non-finite predictions count as errors of |gt|, i.e. 0 px).
      gt: (H, W) ground-truth disparity, pixels, NaN or <= 0 where unknown.
      valid: optional (H, W) bool mask of pixels to score (e.g. non-occluded).
      max_disparity: optional; pixels with gt >= this are left out.
    Returns:
      dict with `n` (scored pixels), `sum_abs` (px), `sum_sq` (px^2), `n_lt1`, `n_lt3`, `n_lt5`.
    """
    pred, gt = _map(pred, "pred"), _map(gt, "gt")
    if pred.shape != gt.shape:
        raise ValueError(f"pred and gt must have the same shape, got {pred.shape} and {gt.shape}")
    mask = valid_disparity_mask(gt, valid, max_disparity)
    err = np.abs(np.where(np.isfinite(pred), pred, 0.0)[mask] - gt[mask])
    out = {"n": int(err.size), "sum_abs": float(err.sum()), "sum_sq": float(np.square(err).sum())}
    for t in DISPARITY_THRESHOLDS_PX:
        out[f"n_lt{int(t)}"] = int(np.count_nonzero(err < t))
    return out


def sample_at_points(pred, uv) -> tuple[np.ndarray, np.ndarray]:
    """Values of the (H, W) map `pred` at pixel coordinates `uv` (M, 2: u = column, v = row, float pixels).

    The nearest pixel is taken (round half to even); returns (values (M,), inside (M,) bool).
    """
    pred = _map(pred, "pred")
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    col, row = np.rint(uv[:, 0]), np.rint(uv[:, 1])
    inside = np.isfinite(col) & np.isfinite(row) & (col >= 0) & (row >= 0)
    inside &= (col < pred.shape[1]) & (row < pred.shape[0])
    values = np.full(uv.shape[0], np.nan)
    values[inside] = pred[row[inside].astype(int), col[inside].astype(int)]
    return values, inside


def depth_from_disparity(disparity, fx: float, baseline_m: float):
    """z = fx * B / d in metres (fx px, B metres, d px); NaN where d <= 0 or not finite."""
    if not fx > 0:
        raise ValueError(f"fx must be positive (pixels), got {fx!r}")
    if not baseline_m > 0:
        raise ValueError(f"baseline_m must be positive (metres), got {baseline_m!r}")
    d = np.asarray(disparity, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(d) & (d > 0), fx * baseline_m / d, np.nan)


def depth_stats(pred, lidar_uvd, fx: float, baseline_m: float, max_depth_m: float | None = None) -> dict:
    """Additive statistics of the depth error at LiDAR points of one frame.

    Args:
      pred: (H, W) predicted disparity of the left view, pixels.
      lidar_uvd: (M, 3) LiDAR points projected to the left view: u (column), v (row), disparity (px).
      fx: focal length, pixels; baseline_m: stereo baseline, metres.
      max_depth_m: optional; points whose true depth is >= this are left out.
    Returns:
      dict with `n` (scored points), `sum_abs` (m), `sum_sq` (m^2), `n_d1`, `n_d2`, `n_d3`.  A point is
      scored when it lies inside the image with a positive finite disparity; a non-positive prediction there
      is clamped to 1e-3 px (a very far depth), so failures are penalised rather than dropped.
    """
    uvd = np.asarray(lidar_uvd, dtype=np.float64)
    if uvd.ndim != 2 or uvd.shape[1] != 3:
        raise ValueError(f"lidar_uvd must be (M, 3) (u, v, disparity), got shape {uvd.shape}")
    values, inside = sample_at_points(pred, uvd[:, :2])
    z_true = depth_from_disparity(uvd[:, 2], fx, baseline_m)
    keep = inside & np.isfinite(z_true)
    if max_depth_m is not None:
        keep &= z_true < max_depth_m
    d_pred = np.where(np.isfinite(values[keep]), values[keep], 0.0)
    z_pred = depth_from_disparity(np.maximum(d_pred, 1e-3), fx, baseline_m)
    z_true = z_true[keep]
    err = np.abs(z_pred - z_true)
    ratio = np.maximum(z_pred / z_true, z_true / z_pred)
    out = {"n": int(err.size), "sum_abs": float(err.sum()), "sum_sq": float(np.square(err).sum())}
    for k in (1, 2, 3):
        out[f"n_d{k}"] = int(np.count_nonzero(ratio < DELTA_BASE ** k))
    return out


def pool_stats(stats: Iterable[Mapping]) -> dict:
    """Sum per-frame statistics (all of one kind) key by key; an empty input gives `{"n": 0}`."""
    total: dict = {}
    for s in stats:
        for key, value in s.items():
            total[key] = total.get(key, 0) + value
    return total or {"n": 0}


def finish_disparity(stats: Mapping) -> dict:
    """`disp_mae`, `disp_rmse` (px), `disp_lt1/3/5` (share in 0..1) from (pooled) `disparity_stats`; NaN if n = 0."""
    n = stats.get("n", 0)
    if n == 0:
        return {name: math.nan for name in DISPARITY_METRICS}
    return {"disp_mae": stats["sum_abs"] / n, "disp_rmse": math.sqrt(stats["sum_sq"] / n),
            "disp_lt1": stats["n_lt1"] / n, "disp_lt3": stats["n_lt3"] / n, "disp_lt5": stats["n_lt5"] / n}


def finish_depth(stats: Mapping) -> dict:
    """`depth_mae`, `depth_rmse` (m), `delta1/2/3` (share in 0..1) from (pooled) `depth_stats`; NaN if n = 0."""
    n = stats.get("n", 0)
    if n == 0:
        return {name: math.nan for name in DEPTH_METRICS}
    return {"depth_mae": stats["sum_abs"] / n, "depth_rmse": math.sqrt(stats["sum_sq"] / n),
            "delta1": stats["n_d1"] / n, "delta2": stats["n_d2"] / n, "delta3": stats["n_d3"] / n}


def disparity_metrics(pred, gt, valid=None, max_disparity: float | None = None) -> dict:
    """One frame's disparity metrics (see `disparity_stats`, `finish_disparity`)."""
    return finish_disparity(disparity_stats(pred, gt, valid, max_disparity))


def depth_metrics(pred, lidar_uvd, fx: float, baseline_m: float, max_depth_m: float | None = None) -> dict:
    """One frame's depth metrics at LiDAR points (see `depth_stats`, `finish_depth`)."""
    return finish_depth(depth_stats(pred, lidar_uvd, fx, baseline_m, max_depth_m))
