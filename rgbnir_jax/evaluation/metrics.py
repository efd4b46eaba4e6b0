"""Stereo metrics as pure numpy functions: disparity errors against dense ground truth, depth errors at LiDAR points.

Every metric is computed from additive per-frame statistics (`disparity_stats`, `depth_stats`: counts and sums),
so `finish_*(pool_stats([a, b]))` equals the metric of both frames' pixels together (the RMSE is the root of the
pooled mean square): the runner stores one small record per frame and method and resumes exactly.

Disparity (pixels, left view): MAE (EPE), RMSE, and the share of valid pixels with |d - d*| < 1, 3, 5 px.

Depth (metres) at LiDAR points: the prediction sampled at the point's pixel, `Z = fx B / (d - offset)` with
offset = cx_left - cx_right (`depth_from_disparity`); the true depth is the point's own Z ((M, 4) points) or the
same inverse of its disparity ((M, 3), as the readers project it).  MAE, RMSE, and delta_k = share of points
with max(Z / Z*, Z* / Z) <= 1.25^k (inclusive, as the paper writes it).  Two depth rules (`depth_rule`):
- capped (`max_depth_m`, `DEFAULT_MAX_DEPTH_M` = 80 m: the KITTI / Eigen et al. convention as monodepth2's
  `evaluate_depth.py` applies it, not the paper's): points at or beyond the cap left out, predictions clipped to
  it, a prediction with no valid depth (not finite, or d at or below the offset) scored at it and counted in
  `depth_fail`;
- no cap (`max_depth_m=None` or inf): the paper's rule as far as it states one (no cap, no failure rule): every
  point with a finite positive true depth counts, failed predictions are left out of MAE, RMSE and delta and
  reported apart (`depth_failures`, `depth_fail`).
A capped frame's statistics also carry the no-cap rule's under `NO_CAP_PREFIX` (`no_cap_stats`), so the paper's
numbers always stand beside numbers made under its rule.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np

DISPARITY_THRESHOLDS_PX = (1.0, 3.0, 5.0)
DELTA_BASE = 1.25

DEFAULT_MAX_DEPTH_M = 80.0  # KITTI / Eigen et al. cap, monodepth2 evaluate_depth.py (module doc); a convention
NO_CAP_PREFIX = "nocap_"  # a capped frame's no-cap statistics (module doc)

DISPARITY_METRICS = ("disp_mae", "disp_bad1", "disp_bad3", "disp_rmse", "disp_lt1", "disp_lt3", "disp_lt5")
DEPTH_METRICS = ("depth_mae", "depth_rmse", "delta1", "delta2", "delta3", "depth_fail", "depth_failures",
                 "depth_points")


def depth_cap(max_depth_m) -> float | None:
    """The maximum depth in metres, or None for no cap (`max_depth_m` None or +inf); ValueError naming
    `max_depth_m` for anything else that is not a positive finite number of metres."""
    number = isinstance(max_depth_m, (int, float, np.integer, np.floating)) and not isinstance(max_depth_m, bool)
    if max_depth_m is None or (number and max_depth_m == math.inf):
        return None
    if not (number and math.isfinite(max_depth_m) and max_depth_m > 0):
        raise ValueError(f"max_depth_m must be a positive number of metres or None (no cap), got {max_depth_m!r}")
    return float(max_depth_m)


def depth_rule(max_depth_m) -> str:
    """One line naming the depth rule of `max_depth_m` (metres, or None / inf: no cap) for the tables."""
    cap = depth_cap(max_depth_m)
    failure = "no valid depth: disparity at or below the principal-point offset, or not finite"
    if cap is None:
        return ("no depth cap (the paper's rule): every LiDAR point scored; failed predictions (" + failure +
                ") left out of MAE, RMSE and delta and reported apart (depth_failures, depth_fail)")
    return (f"maximum depth {cap:g} m (the KITTI / Eigen et al. convention, monodepth2): LiDAR points at or "
            f"beyond it left out, predictions clipped to it, failed predictions ({failure}) scored at {cap:g} m")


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
    """Additive statistics of |pred - gt| over one frame's valid pixels (`valid_disparity_mask`): `n` (scored
    pixels), `sum_abs` (px), `sum_sq` (px^2), `n_lt1`, `n_lt3`, `n_lt5`.  `pred`, `gt`: (H, W) disparities in
    pixels, gt NaN or <= 0 where unknown; a non-finite prediction is scored as 0 px."""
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
    """(values (M,), inside (M,) bool) of the (H, W) map `pred` at the nearest pixel (round half to even) of
    each of the (M, 2) coordinates `uv` (u = column, v = row, float pixels)."""
    pred = _map(pred, "pred")
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    col, row = np.rint(uv[:, 0]), np.rint(uv[:, 1])
    inside = np.isfinite(col) & np.isfinite(row) & (col >= 0) & (row >= 0)
    inside &= (col < pred.shape[1]) & (row < pred.shape[0])
    values = np.full(uv.shape[0], np.nan)
    values[inside] = pred[row[inside].astype(int), col[inside].astype(int)]
    return values, inside


def principal_point_offset(calibration: Mapping) -> float:
    """`cx_left - cx_right` in pixels, the disparity of a point at infinity: from the calibration's 3x3 `K_left` /
    `K_right` (or the release's `mtx_left` / `mtx_right`), else `-doffs` (Middlebury's `Z = B f / (d + doffs)`),
    else 0."""
    if not isinstance(calibration, Mapping):
        raise ValueError(f"calibration must be a dict, got {type(calibration).__name__}")
    for left, right in (("K_left", "K_right"), ("mtx_left", "mtx_right")):
        if left in calibration and right in calibration:
            kl, kr = (np.asarray(calibration[k], np.float64) for k in (left, right))
            if kl.shape != (3, 3) or kr.shape != (3, 3):
                raise ValueError(f"calibration {left} and {right} must be 3x3, got {kl.shape} and {kr.shape}")
            return float(kl[0, 2] - kr[0, 2])
    if "doffs" in calibration:
        return -float(calibration["doffs"])
    return 0.0


def depth_from_disparity(disparity, fx: float, baseline_m: float, offset_px: float = 0.0):
    """`Z = fx B / (d - offset)` in metres (fx px, B metres, d px, offset = cx_left - cx_right px); NaN where
    `d - offset <= 0` or d is not finite.  The release converts LiDAR disparity back to depth this way
    (`dataloader/image_process.py`, `disparity_points_to_depth_with_cal`) and projects with the inverse,
    `d = fx B / Z + offset` (`rgbnir_jax.data.lidar.project_lidar`); the paper writes `fx B / d` (offset 0)."""
    if not fx > 0:
        raise ValueError(f"fx must be positive (pixels), got {fx!r}")
    if not baseline_m > 0:
        raise ValueError(f"baseline_m must be positive (metres), got {baseline_m!r}")
    if not math.isfinite(offset_px):
        raise ValueError(f"offset_px must be finite (pixels), got {offset_px!r}")
    d = np.asarray(disparity, dtype=np.float64) - offset_px
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(d) & (d > 0), fx * baseline_m / d, np.nan)


def _lidar(points) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"lidar_uvd must be (M, 3) (u, v, disparity) or (M, 4) (u, v, disparity, Z metres), "
                         f"got shape {pts.shape}")
    return pts


def depth_stats(pred, lidar_uvd, fx: float, baseline_m: float, *, offset_px: float = 0.0,
                max_depth_m: float | None = DEFAULT_MAX_DEPTH_M) -> dict:
    """Additive statistics of the depth error at the LiDAR points of one frame (module doc).

    Args:
      pred: (H, W) predicted disparity of the left view, pixels.
      lidar_uvd: (M, 3) LiDAR points in the left view: u (column), v (row), disparity (px); or (M, 4) with the
        point's own depth Z in metres as the fourth column.
      fx: focal length, pixels; baseline_m: stereo baseline, metres; offset_px: `cx_left - cx_right`, pixels
        (`principal_point_offset(calibration)`).
      max_depth_m: the maximum depth, metres; None or `math.inf`: no cap.
    Returns:
      dict with `n` (points in the errors), `n_points` (without a cap only: the points inside the image with a
      finite positive true depth), `sum_abs` (m), `sum_sq` (m^2), `n_d1`, `n_d2`, `n_d3` (points within
      1.25^k), `n_fail` (points whose prediction gives no depth); with a cap, also the no-cap rule's
      statistics, each key prefixed with `NO_CAP_PREFIX`.
    """
    cap = depth_cap(max_depth_m)
    pts = _lidar(lidar_uvd)
    values, inside = sample_at_points(pred, pts[:, :2])
    if pts.shape[1] == 4:
        z_true = np.where(np.isfinite(pts[:, 3]) & (pts[:, 3] > 0), pts[:, 3], np.nan)
    else:
        z_true = depth_from_disparity(pts[:, 2], fx, baseline_m, offset_px)
    keep = inside & np.isfinite(z_true)
    z_pred = depth_from_disparity(values[keep], fx, baseline_m, offset_px)
    out = _rule_stats(z_pred, z_true[keep], cap)
    if cap is not None:
        out.update({NO_CAP_PREFIX + k: v for k, v in _rule_stats(z_pred, z_true[keep], None).items()})
    return out


def _rule_stats(z_pred: np.ndarray, z_true: np.ndarray, cap: float | None) -> dict:
    """`depth_stats`' counts and sums for (K,) predicted (NaN: failed) and true depths, metres, under `cap`."""
    if cap is not None:
        near = z_true < cap
        z_pred, z_true = z_pred[near], z_true[near]
    failed = ~np.isfinite(z_pred)
    if cap is None:  # no depth to compare: counted apart, not scored
        z_pred, z_true = z_pred[~failed], z_true[~failed]
    else:
        z_pred = np.where(failed, cap, np.minimum(z_pred, cap))
    err = np.abs(z_pred - z_true)
    ratio = np.maximum(z_pred / z_true, z_true / z_pred)
    out = {"n": int(err.size), "sum_abs": float(err.sum()), "sum_sq": float(np.square(err).sum())}
    for k in (1, 2, 3):
        out[f"n_d{k}"] = int(np.count_nonzero(ratio <= DELTA_BASE ** k))  # the paper's "<= 1.25^k"
    out["n_fail"] = int(np.count_nonzero(failed))
    if cap is None:  # capped, every point is scored (n_points == n): left out, so records of either age pool
        out["n_points"] = int(failed.size)
    return out


def no_cap_stats(stats: Mapping) -> dict | None:
    """The no-cap rule's statistics of (pooled) `depth_stats`: a capped record's prefixed ones, a no-cap record
    itself (it has `n_points`), None for a capped record written before they were kept."""
    prefixed = {k[len(NO_CAP_PREFIX):]: v for k, v in stats.items() if k.startswith(NO_CAP_PREFIX)}
    if prefixed:
        return prefixed
    return dict(stats) if "n_points" in stats else None


def pool_stats(stats: Iterable[Mapping]) -> dict:
    """Sum per-frame statistics (all of one kind) key by key; an empty input gives `{"n": 0}`."""
    total: dict = {}
    for s in stats:
        for key, value in s.items():
            total[key] = total.get(key, 0) + value
    return total or {"n": 0}


def finish_disparity(stats: Mapping) -> dict:
    """`disp_mae` (the end-point error, EPE: mean |d - d_gt|), `disp_rmse` (px), `disp_lt1/3/5` (share of pixels
    with an error under 1, 3, 5 px) and `disp_bad1/3` (the others: bad-1, bad-3), shares in 0..1, from (pooled)
    `disparity_stats`; NaN if n = 0."""
    n = stats.get("n", 0)
    if n == 0:
        return {name: math.nan for name in DISPARITY_METRICS}
    return {"disp_mae": stats["sum_abs"] / n, "disp_rmse": math.sqrt(stats["sum_sq"] / n),
            "disp_lt1": stats["n_lt1"] / n, "disp_lt3": stats["n_lt3"] / n, "disp_lt5": stats["n_lt5"] / n,
            "disp_bad1": 1.0 - stats["n_lt1"] / n, "disp_bad3": 1.0 - stats["n_lt3"] / n}


def finish_depth(stats: Mapping) -> dict:
    """`depth_mae`, `depth_rmse` (m), `delta1/2/3` (shares in 0..1) over the scored points, `depth_fail` (share
    of the LiDAR points whose prediction had no depth), `depth_failures` and `depth_points` (counts) from
    (pooled) `depth_stats`; errors NaN where no point was scored, everything NaN where there was no point.
    Statistics without `n_points` (the capped rule) count every point as scored."""
    n = stats.get("n", 0)
    points = stats.get("n_points", n)
    out = {name: math.nan for name in DEPTH_METRICS}
    if points == 0:
        return out
    if n:
        out.update({"depth_mae": stats["sum_abs"] / n, "depth_rmse": math.sqrt(stats["sum_sq"] / n),
                    "delta1": stats["n_d1"] / n, "delta2": stats["n_d2"] / n, "delta3": stats["n_d3"] / n})
    out.update({"depth_fail": stats.get("n_fail", 0) / points, "depth_failures": stats.get("n_fail", 0),
                "depth_points": points})
    return out


def disparity_metrics(pred, gt, valid=None, max_disparity: float | None = None) -> dict:
    """One frame's disparity metrics (see `disparity_stats`, `finish_disparity`)."""
    return finish_disparity(disparity_stats(pred, gt, valid, max_disparity))


def depth_metrics(pred, lidar_uvd, fx: float, baseline_m: float, *, offset_px: float = 0.0,
                  max_depth_m: float | None = DEFAULT_MAX_DEPTH_M) -> dict:
    """One frame's depth metrics at LiDAR points (see `depth_stats`, `finish_depth`)."""
    return finish_depth(depth_stats(pred, lidar_uvd, fx, baseline_m, offset_px=offset_px,
                                    max_depth_m=max_depth_m))
