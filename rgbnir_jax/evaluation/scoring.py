"""Scoring one method's disparity on one frame, the evaluation's pure step: a frame and what the method
returned in, the record `frames.jsonl` keeps out (its kinds and fields: `runner.py`'s module doc)."""

from __future__ import annotations

import numpy as np

from . import benchmark_metrics, metrics

__all__ = ["condition_of", "frame_stats", "frame_fields", "result_record", "method_error_record",
           "bad_frame_record"]


def condition_of(frame: dict) -> str:
    """The frame's lighting condition; a standard RGB benchmark's frames (no lighting label) are named after
    their benchmark (`middlebury`, `eth3d`, `kitti2015`, ...), other unlabelled frames `unknown`."""
    condition = str(frame.get("condition") or "unknown")
    if condition == "unknown" and frame.get("benchmark"):
        return str(frame["benchmark"])
    return condition


def frame_stats(pred: np.ndarray, frame: dict, max_depth_m: float = metrics.DEFAULT_MAX_DEPTH_M
                ) -> tuple[dict | None, dict | None, dict | None]:
    """(disparity stats, depth stats, benchmark stats) of the (H, W) disparity `pred` (px), each None where
    the frame has no such ground truth: the dense `disparity`; the `lidar_uvd` points, or on a benchmark item
    its scored ground-truth pixels, with the frame's calibration, up to `max_depth_m` (inf: no cap); the
    benchmark's own statistics (`benchmark_metrics.frame_benchmark_stats`)."""
    gt = frame.get("disparity")
    disp = None
    if gt is not None and np.isfinite(gt).any():
        disp = metrics.disparity_stats(pred, gt)
    bench = benchmark_metrics.frame_benchmark_stats(pred, frame)
    uvd = frame.get("lidar_uvd")
    if uvd is None and bench is not None:
        uvd = benchmark_metrics.dense_depth_points(frame)
    depth = None
    if uvd is not None and len(uvd):
        cal = frame["calibration"]
        depth = metrics.depth_stats(pred, uvd, cal["fx"], cal["baseline_m"],
                                    offset_px=metrics.principal_point_offset(cal), max_depth_m=max_depth_m)
    return disp, depth, bench


def _fingerprint(fingerprint: str | None) -> dict:
    return {} if fingerprint is None else {"inputs": fingerprint}


def frame_fields(frame: dict, index: int, fingerprint: str | None = None) -> dict:
    """What every record of a loaded frame says of it: `index`, `frame_id`, `condition` and `inputs`."""
    return {"index": index, "frame_id": str(frame["frame_id"]), "condition": condition_of(frame),
            **_fingerprint(fingerprint)}


def result_record(frame: dict, index: int, method: str, pred: np.ndarray, extra, seconds: float, *,
                  max_depth_m: float = metrics.DEFAULT_MAX_DEPTH_M, fingerprint: str | None = None) -> dict:
    """The `result` record of `method`'s (H, W) disparity `pred` (px) on item `index`, computed in `seconds`,
    with the method's JSON-able `extra`."""
    disp, depth, bench = frame_stats(pred, frame, max_depth_m)
    return {"kind": "result", **frame_fields(frame, index, fingerprint), "method": method, "disparity": disp,
            "depth": depth, "benchmark": bench, "seconds": seconds, "extra": extra}


def method_error_record(frame: dict, index: int, method: str, error: BaseException,
                        fingerprint: str | None = None) -> dict:
    """The record of `method` raising `error` on `frame`."""
    return {"kind": "method_error", **frame_fields(frame, index, fingerprint), "method": method,
            "error": f"{type(error).__name__}: {error}"}


def bad_frame_record(index: int, error: BaseException, fingerprint: str | None = None) -> dict:
    """The record of the dataset's item `index` failing to load with `error` (method `*`: every method)."""
    return {"kind": "bad_frame", "index": index, "method": "*", "error": f"{type(error).__name__}: {error}",
            **_fingerprint(fingerprint)}
