"""Pooling the per-frame records into `results.json`, and the tables (markdown, CSV).

`results.json` is `{condition: {method: {metric: value}}}`: the lighting groups present (day, night, indoor,
dark-indoor, then others) and `all`; the metrics of `metrics.py` pooled over the condition's frames, on the RGB
benchmarks also `bench_epe` / `bench_bad` (non-occluded), `bench_epe_all` / `bench_bad_all` and `bench_rule`
(`benchmark_metrics.py`), `frames`, for SGBM `density` (mean share of pixels it estimated), and `paper_rule`:
the depth metrics under the paper's rule whatever the run's cap (`paper_tables`).  Undefined values are `null`;
what could not be scored goes to `counts.json`.

Tables: one per metric, a row per method (the registry's order), a column per condition and `all`, and the
method's source and variant.  Every depth table states its depth rule (`metrics.depth_rule`); on the released
real test data (`paper_comparison`) the paper's tables follow (`paper_tables`), elsewhere the report says why not.
"""

from __future__ import annotations

import csv
import json
import math
import pathlib

from rgbnir_jax.contract import CONDITIONS

from . import benchmark_metrics, metrics, paper_tables
from .methods import METHODS
from .paper_tables import paper_comparison

__all__ = ["TABLE_METRICS", "aggregate", "count_problems", "latest_results", "method_source", "metric_unit",
           "paper_comparison", "summary_rows", "table_rows", "write_report"]

TABLE_METRICS = {  # name: (title, unit, digits)
    "bench_epe": ("End-point error, the benchmark's protocol", "px, mean of per-image EPE over the valid pixels, "
                  "non-occluded where the benchmark says; lower is better", 3),
    "bench_bad": ("Bad pixels, the benchmark's threshold", "share: Middlebury error > 2 px, ETH3D > 1 px, KITTI "
                  "D1 > 3 px and > 5%; lower is better", 4),
    "disp_mae": ("Disparity EPE", "px, mean end-point error |d - d_gt| over the valid pixels; lower is better", 3),
    "disp_bad1": ("Bad-1", "share of pixels with a disparity error of 1 px or more; lower is better", 3),
    "disp_bad3": ("Bad-3", "share of pixels with a disparity error of 3 px or more; lower is better", 3),
    "depth_mae": ("Depth MAE", "m, lower is better", 3), "depth_rmse": ("Depth RMSE", "m, lower is better", 3),
    "delta1": ("delta <= 1.25", "share, higher is better", 3), "delta2": ("delta <= 1.25^2", "share", 3),
    "delta3": ("delta <= 1.25^3", "share", 3),
    "depth_fail": ("Depth failure rate", "share of LiDAR points with no valid predicted depth, scored at the "
                   "maximum depth; lower is better", 3),
    "depth_failures": ("Depth failures", "LiDAR points with no valid predicted depth, of `depth_points` in "
                       "results.json", 0),
    "disp_rmse": ("Disparity RMSE", "px, lower is better", 3),
    "disp_lt1": ("Disparity error < 1 px", "share, higher is better", 3),
    "disp_lt3": ("Disparity error < 3 px", "share", 3), "disp_lt5": ("Disparity error < 5 px", "share", 3),
}


def _clean(value):
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _registry_order(names) -> list[str]:
    """`names` in the method registry's order, unknown ones after it, sorted."""
    names = set(names)
    return [m for m in METHODS if m in names] + sorted(names - set(METHODS))


def _label(method: str) -> str:
    return METHODS[method].label if method in METHODS else method


def latest_results(records: list[dict]) -> dict[tuple[int, str], dict]:
    """{(index, method): record} of the `result` records (a later record of a pair replaces an earlier one)."""
    return {(r["index"], r["method"]): r for r in records if r["kind"] == "result"}


def aggregate(records: list[dict]) -> dict:
    """results.json's dict from the runner's records (see module doc)."""
    results = latest_results(records).values()
    present = {r["condition"] for r in results}
    conditions = [c for c in CONDITIONS if c in present] + sorted(present - set(CONDITIONS))
    out = {}
    for condition in conditions + ["all"]:
        table = {}
        for method in _registry_order(r["method"] for r in results):
            rows = [r for r in results if r["method"] == method and condition in ("all", r["condition"])]
            if not rows:
                continue
            values = metrics.finish_disparity(metrics.pool_stats(r["disparity"] for r in rows if r["disparity"]))
            values.update(metrics.finish_depth(metrics.pool_stats(r["depth"] for r in rows if r["depth"])))
            no_cap = [metrics.no_cap_stats(r["depth"]) for r in rows if r["depth"]]
            if no_cap and all(stats is not None for stats in no_cap):  # every record has them (module doc)
                values[paper_tables.PAPER_RULE_KEY] = {
                    k: _clean(v) for k, v in metrics.finish_depth(metrics.pool_stats(no_cap)).items()}
            bench = [r["benchmark"] for r in rows if r.get("benchmark")]
            if bench:
                values.update(benchmark_metrics.finish_benchmark(bench))
                values["bench_rule"] = "; ".join(benchmark_metrics.BENCHMARK_RULES[b].describe()
                                                 for b in sorted({f["noc"]["benchmark"] for f in bench}))
            values["frames"] = len(rows)
            dens = [r["extra"]["density"] for r in rows if "density" in r.get("extra", {})]
            if dens:
                values["density"] = sum(dens) / len(dens)
            table[method] = {k: _clean(v) for k, v in values.items()}
        out[condition] = table
    return out


def _scored(record: dict) -> bool:
    return any(stats and stats.get("n", 0) > 0 for stats in (record["disparity"], record["depth"]))


def count_problems(records: list[dict], n_frames: int, skipped_methods: dict[str, str]) -> dict:
    """Counts for the report: frames, frames run (some method gave a result), frames scored (some result has
    at least one scored pixel or LiDAR point), unreadable frames, frames without LiDAR points / dense GT,
    method errors."""
    results = list(latest_results(records).values())
    by_frame: dict[int, list] = {}
    for r in results:
        by_frame.setdefault(r["index"], []).append(r)
    bad = [r for r in records if r["kind"] == "bad_frame"]
    errors = [r for r in records if r["kind"] == "method_error"]
    return {
        "frames": n_frames, "frames_run": len(by_frame),
        "frames_scored": sum(1 for rs in by_frame.values() if any(_scored(r) for r in rs)),
        "unreadable_frames": len(bad),
        "unreadable": [f"frame {r['index']}: {r['error']}" for r in bad[:20]],
        "frames_without_lidar": sum(1 for rs in by_frame.values() if not rs[0]["depth"]),
        "frames_without_dense_gt": sum(1 for rs in by_frame.values() if not rs[0]["disparity"]),
        "method_errors": len(errors),
        "errors": [f"{r['method']} on {r['frame_id']}: {r['error']}" for r in errors[:20]],
        "skipped_methods": dict(skipped_methods),
    }


def _fmt(value, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def method_source(method: str, sources: dict[str, str] | None = None) -> str:
    """The source (paper or original code) and variant of `method`: from `sources`, else the registry."""
    if sources and method in sources:
        return sources[method]
    return METHODS[method].source if method in METHODS else ""


def table_rows(results: dict, metric: str, sources: dict[str, str] | None = None, *, with_source: bool = True
               ) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one metric's table: method label, one cell per condition (the run's own depth rule),
    and (`with_source`) the method's source and variant (`method_source`)."""
    conditions = list(results)
    digits = TABLE_METRICS[metric][2]
    rows = [[_label(m)] + [_fmt(results[c].get(m, {}).get(metric), digits) for c in conditions]
            + ([method_source(m, sources)] if with_source else [])
            for m in _registry_order(m for c in conditions for m in results[c])]
    return ["method"] + conditions + (["source (variant)"] if with_source else []), rows


SUMMARY_NAMES = {"disp_mae": "EPE", "disp_bad1": "bad-1", "disp_bad3": "bad-3", "depth_mae": "depth MAE",
                 "depth_rmse": "depth RMSE", "delta1": "delta<=1.25"}


def summary_rows(overall: dict, metric_names) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one table over all conditions: a row per method, a column per metric of
    `metric_names` that some method has (`overall`: `results["all"]`)."""
    shown = [m for m in metric_names if any(v.get(m) is not None for v in overall.values())]
    if not shown:
        return [], []
    rows = [[_label(m)] + [_fmt(overall[m].get(k), TABLE_METRICS[k][2]) for k in shown]
            for m in _registry_order(overall)]
    return ["method"] + [SUMMARY_NAMES.get(k, k) for k in shown], rows


def metric_unit(metric: str, max_depth_m=metrics.DEFAULT_MAX_DEPTH_M) -> str:
    """The unit text of `metric`'s table; the failure rate's says what happened to the failures under the rule
    of `max_depth_m` (metres, or None: no cap)."""
    if metric == "depth_fail" and metrics.depth_cap(max_depth_m) is None:
        return "share of LiDAR points with no valid predicted depth, left out of the errors; lower is better"
    return TABLE_METRICS[metric][1]


def write_report(out, results: dict, counts: dict, *, title: str, sources: dict[str, str] | None = None,
                 max_depth_m=metrics.DEFAULT_MAX_DEPTH_M, paper: tuple[bool, str] | None = None
                 ) -> list[pathlib.Path]:
    """Write results.json, counts.json, results.md and results.csv under `out`; returns their paths.

    `sources`: {method: source text} overriding the registry's (e.g. `MethodRunner.source`, which names the
    learned fusion's batching).  `max_depth_m`: the depth rule the results were computed with (metres, or
    None: no cap), stated under the title, in `counts.json` (`depth_rule`) and as the CSV's `depth_rule` row.
    `paper`: `paper_comparison(dataset)`; the paper's tables (`paper_tables.markdown`, `paper_tables.csv_rows`)
    are written only when it says True (default: not, no reason given).
    """
    out = pathlib.Path(out)
    show_paper, paper_why = paper or (False, "")
    rule = metrics.depth_rule(max_depth_m)
    counts = {**counts, "depth_rule": rule, "paper_tables": show_paper, "paper_tables_why": paper_why}
    paths = [out / "results.json", out / "counts.json", out / "results.md", out / "results.csv"]
    paths[0].write_text(json.dumps(results, indent=1))
    paths[1].write_text(json.dumps(counts, indent=1))
    lines = [f"# Evaluation: {title}", "", f"- depth rule: {rule}"]
    if show_paper:
        cap = metrics.depth_cap(max_depth_m)
        lines += ["- the paper's tables: after this run's, beside its numbers under the paper's depth rule (no cap, "
                  "failures apart)" + ("" if cap is None else f", not under the {cap:g} m cap of the tables above")]
    elif paper_why:
        lines += [f"- the paper's numbers are not shown: {paper_why}"]
    lines += [""]
    depth_shown = False
    with open(paths[3], "w", newline="") as f:
        writer = csv.writer(f)
        for metric, (name, _, _) in TABLE_METRICS.items():
            header, rows = table_rows(results, metric, sources)
            if not rows or all(set(r[1:len(results) + 1]) == {"-"} for r in rows):
                continue
            depth_shown |= metric in metrics.DEPTH_METRICS
            lines += [f"## {name} ({metric_unit(metric, max_depth_m)})", "", "| " + " | ".join(header) + " |",
                      "|" + "|".join(["---"] + ["---:"] * (len(header) - 2) + ["---"]) + "|"]
            lines += ["| " + " | ".join(r) + " |" for r in rows] + [""]
            writer.writerow(["metric"] + header)
            writer.writerows([[metric] + r for r in rows])
        if depth_shown:
            writer.writerow(["depth_rule", rule])
        if show_paper:
            writer.writerow(["table", "method", "condition", "metric", "this run", "paper"])
            writer.writerows(paper_tables.csv_rows(results))
            writer.writerow(["paper_depth_rule", paper_tables.RULE])
    if show_paper:
        lines += paper_tables.markdown(results)
    lines += ["## Counts", "", f"- frames: {counts['frames']}, run: {counts['frames_run']}, scored: "
              f"{counts['frames_scored']}, unreadable: {counts['unreadable_frames']}",
              f"- frames without LiDAR points (no depth metrics): {counts['frames_without_lidar']}",
              f"- frames without dense ground truth (no disparity metrics): {counts['frames_without_dense_gt']}",
              f"- method errors: {counts['method_errors']}"]
    lines += [f"  - {e}" for e in counts["errors"]] + [f"- unreadable: {e}" for e in counts["unreadable"]]
    lines += [f"- skipped {m}: {why}" for m, why in counts["skipped_methods"].items()]
    paths[2].write_text("\n".join(lines) + "\n")
    return paths
