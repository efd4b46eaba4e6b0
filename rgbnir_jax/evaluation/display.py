"""How a disparity map is shown: its colour range, and sparse ground truth spread into visible discs.

`disparity_range` is the one colour range of every disparity picture (`eval.py`'s figures, `rgbnir-stereo`'s
colour PNG): the ground truth's, else each map's own middle values, so a few wild predictions do not squeeze
the scene into one colour.
"""

from __future__ import annotations

import numpy as np

GT_PERCENTILES = (1.0, 99.0)
PREDICTION_PERCENTILES = (2.0, 98.0)
FENCE_IQR = 3.0  # Tukey's "far out" fence: values beyond 3 interquartile ranges of the quartiles
SPARSE_SHARE = 0.5  # ground truth known at fewer pixels than this share is drawn as discs


def _finite(values) -> np.ndarray:
    values = np.asarray(values, np.float64).ravel()
    return values[np.isfinite(values)]


def prediction_range(disparity) -> tuple[float, float] | None:
    """(lo, hi) px of one predicted map: its finite values' 2nd..98th percentiles, each kept within 3
    interquartile ranges of the quartiles; None without a finite value."""
    values = _finite(disparity)
    if not values.size:
        return None
    lo, q1, q3, hi = np.percentile(values, [PREDICTION_PERCENTILES[0], 25.0, 75.0, PREDICTION_PERCENTILES[1]])
    fence = FENCE_IQR * (q3 - q1)
    return float(max(lo, q1 - fence)), float(min(hi, q3 + fence))


def disparity_range(*disparities, ground_truth=None) -> tuple[float, float]:
    """(lo, hi) in px, hi > lo, for a colour map of the (H, W) `disparities` (NaN / inf unknown): the finite
    `ground_truth`'s 1st..99th percentiles, else the median of the maps' `prediction_range`s, else (0, 1); a
    flat range is widened to 1 px."""
    truth = _finite(ground_truth) if ground_truth is not None else np.zeros(0)
    if truth.size:
        lo, hi = (float(v) for v in np.percentile(truth, GT_PERCENTILES))
    else:
        ranges = [r for r in map(prediction_range, disparities) if r is not None]
        if not ranges:
            return 0.0, 1.0
        lo, hi = (float(v) for v in np.median(np.asarray(ranges), axis=0))
    if hi - lo < 1e-6:
        lo, hi = lo - 0.5, hi + 0.5
    return lo, hi


def is_sparse(ground_truth) -> bool:
    """True when `ground_truth` ((H, W), NaN unknown) is known at some but fewer than half its pixels (LiDAR
    points, a capture's projected scan)."""
    known = np.isfinite(np.asarray(ground_truth, np.float64))
    return bool(known.any()) and known.mean() < SPARSE_SHARE


def disc_owners(known: np.ndarray, radius: float) -> np.ndarray:
    """(H, W) int64: per pixel, the flat index of the nearest `known` pixel no farther than `radius` pixels
    (Euclidean), else -1; `spread` through it draws every sparse point as a disc, the nearer point winning."""
    known = np.asarray(known, bool)
    h, w = known.shape
    owner = np.where(known, np.arange(h * w).reshape(h, w), -1)
    r = max(float(radius), 0.0)
    reach = int(r)
    offsets = sorted(((dy, dx) for dy in range(-reach, reach + 1) for dx in range(-reach, reach + 1)
                      if 0 < dy * dy + dx * dx <= r * r), key=lambda o: o[0] ** 2 + o[1] ** 2)
    source = owner.copy()
    for dy, dx in offsets:  # nearest first: a pixel keeps the first owner that reaches it
        target = owner[max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)]
        shifted = source[max(-dy, 0):h + min(-dy, 0), max(-dx, 0):w + min(-dx, 0)]
        empty = target < 0
        target[empty] = shifted[empty]
    return owner


def spread(values: np.ndarray, owners: np.ndarray) -> np.ndarray:
    """`values` ((H, W)) taken at each pixel's owner (`disc_owners`); NaN where a pixel has none."""
    flat = np.asarray(values, np.float32).ravel()
    return np.where(owners >= 0, flat[np.maximum(owners, 0)], np.nan).astype(np.float32)
