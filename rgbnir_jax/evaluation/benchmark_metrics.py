"""The standard stereo benchmarks' own metrics, as RAFT-Stereo's `evaluate_stereo.py` computes them.

Per frame, on the scored pixels (finite, positive ground truth, and the non-occluded ones where the benchmark
gives `mask0nocc.png`): EPE = |d - d*| (px), and the bad-pixel share under the benchmark's threshold
(`BENCHMARK_RULES`): Middlebury 2014 error > 2 px, ETH3D > 1 px, KITTI 2012 / 2015 D1: > 3 px *and* > 5 % of
the true disparity (the KITTI devkit's definition; `validate_kitti` tests only > 3 px).  Over frames, EPE is
the mean of per-image EPEs; the bad share the mean of per-image shares (Middlebury, ETH3D) or pooled over all
pixels (KITTI), as `evaluate_stereo.py` pools them.

Departure from the reference: `validate_middlebury` keeps pixels with `mask0nocc >= -0.5`, i.e. every pixel,
and `validate_eth3d` ignores the mask; here the non-occluded pixels are scored (the mask's purpose), and
`scope="all"` gives the reference's pixel set (`results.json` carries both).  Per-frame statistics are
additive, so a resumed evaluation pools to the same numbers.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Iterable, Mapping

import numpy as np


@dataclasses.dataclass(frozen=True)
class BenchmarkRule:
    """One benchmark's bad-pixel test and pooling: `error > bad_px` (and `> relative * d*` when given),
    `pooled`: the bad share is pooled over all pixels (KITTI) rather than a mean of per-image shares."""

    label: str
    bad_px: float
    relative: float | None = None
    pooled: bool = False

    def describe(self) -> str:
        rel = f" and > {self.relative:.0%} of the true disparity" if self.relative else ""
        return f"{self.label}: error > {self.bad_px:g} px{rel}"


BENCHMARK_RULES = {
    "middlebury": BenchmarkRule("Middlebury bad 2.0", 2.0),
    "eth3d": BenchmarkRule("ETH3D bad 1.0", 1.0),
    "kitti2015": BenchmarkRule("KITTI D1", 3.0, 0.05, pooled=True),
    "kitti2012": BenchmarkRule("KITTI D1", 3.0, 0.05, pooled=True),
}
SCOPES = ("noc", "all")


def _rule(benchmark: str) -> BenchmarkRule:
    if benchmark not in BENCHMARK_RULES:
        raise ValueError(f"benchmark must be one of {sorted(BENCHMARK_RULES)}, got {benchmark!r}")
    return BENCHMARK_RULES[benchmark]


def benchmark_stats(pred, gt, benchmark: str, mask_nocc=None, *, scope: str = "noc") -> dict:
    """One frame's statistics under `benchmark`'s rule (a key of `BENCHMARK_RULES`): {"benchmark", "n" (scored
    pixels), "sum_abs" (px), "n_bad", "frame_epe" (px), "frame_bad" (share; both NaN when n = 0)}.  `pred`, `gt`:
    (H, W) disparities in pixels (gt NaN, inf or <= 0 where unknown; a non-finite prediction scored as 0 px);
    `mask_nocc`: (H, W) bool, True on non-occluded pixels, used with `scope="noc"` ("all": every valid pixel)."""
    rule = _rule(benchmark)
    if scope not in SCOPES:
        raise ValueError(f"scope must be one of {SCOPES}, got {scope!r}")
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    if pred.ndim != 2 or pred.shape != gt.shape:
        raise ValueError(f"pred and gt must be (H, W) maps of one shape, got {pred.shape} and {gt.shape}")
    valid = np.isfinite(gt) & (gt > 0)
    if scope == "noc" and mask_nocc is not None:
        mask_nocc = np.asarray(mask_nocc, bool)
        if mask_nocc.shape != gt.shape:
            raise ValueError(f"mask_nocc must have the ground truth's shape {gt.shape}, got {mask_nocc.shape}")
        valid &= mask_nocc
    truth = gt[valid]
    err = np.abs(np.where(np.isfinite(pred), pred, 0.0)[valid] - truth)
    bad = err > rule.bad_px
    if rule.relative is not None:
        bad &= err > rule.relative * truth
    n = int(err.size)
    return {"benchmark": benchmark, "n": n, "sum_abs": float(err.sum()), "n_bad": int(np.count_nonzero(bad)),
            "frame_epe": float(err.mean()) if n else math.nan, "frame_bad": float(bad.mean()) if n else math.nan}


def frame_benchmark_stats(pred, frame: Mapping) -> dict | None:
    """{"noc": stats, "all": stats} of a benchmark item (it has `benchmark` and a `disparity` with values), else
    None."""
    benchmark, gt = frame.get("benchmark"), frame.get("disparity")
    if benchmark not in BENCHMARK_RULES or gt is None or not np.isfinite(gt).any():
        return None
    return {scope: benchmark_stats(pred, gt, benchmark, frame.get("mask_nocc"), scope=scope) for scope in SCOPES}


def finish_benchmark(frames: Iterable[Mapping]) -> dict:
    """`bench_epe`, `bench_bad` (non-occluded) and `bench_epe_all`, `bench_bad_all` over `frame_benchmark_stats`
    results, pooled as the module doc says; frames with no scored pixel left out (NaN when none is left).
    Frames of benchmarks with different rules get a mean EPE and no bad share (NaN)."""
    frames = list(frames)
    out = {}
    for scope, suffix in (("noc", ""), ("all", "_all")):
        stats = [f[scope] for f in frames if f and f[scope]["n"] > 0]
        rules = {_rule(s["benchmark"]) for s in stats}
        out[f"bench_epe{suffix}"] = float(np.mean([s["frame_epe"] for s in stats])) if stats else math.nan
        if len(rules) != 1:  # none, or a folder mixing benchmarks of different rules: no one bad-pixel share
            out[f"bench_bad{suffix}"] = math.nan
            continue
        rule = rules.pop()
        out[f"bench_bad{suffix}"] = (sum(s["n_bad"] for s in stats) / sum(s["n"] for s in stats) if rule.pooled
                                     else float(np.mean([s["frame_bad"] for s in stats])))
    return out


def dense_depth_points(frame: Mapping) -> np.ndarray | None:
    """(M, 3) u, v, true disparity of a benchmark item's scored pixels (valid and, where given, non-occluded),
    for depth metrics with the calibration's `doffs` (`metrics.depth_stats`; Middlebury's Z = f B / (d + doffs));
    None for other items."""
    if frame.get("benchmark") not in BENCHMARK_RULES or "calibration" not in frame:
        return None
    gt = np.asarray(frame["disparity"], np.float64)
    valid = np.isfinite(gt) & (gt > 0)
    if frame.get("mask_nocc") is not None:
        valid &= np.asarray(frame["mask_nocc"], bool)
    v, u = np.nonzero(valid)
    return np.stack([u, v, gt[v, u]], axis=1).astype(np.float64)
