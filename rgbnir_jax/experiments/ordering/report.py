"""The ordering experiment's claims, table and figure (`experiment.py` runs the models).

`claims(results)` checks, on `evaluation.report.aggregate`'s table, in disparity EPE and in depth RMSE at the
LiDAR points under the paper's rule (no depth cap, failed predictions counted apart):
1. each learned method beats SGBM on the same input in every lighting condition (RAFT-Stereo on RGB against
   SGBM on RGB, on the learned fusion against SGBM on it, the feature fusion against the best SGBM on an input
   made from both sensors: NIR, channel sum, learned fusion);
2. in the dark (night, dark indoor): feature fusion < learned image fusion < RAFT-Stereo on RGB, the paper's
   ordering (Table 1, depth RMSE 6.747 < 7.567 < 8.943 m);
3. the feature fusion fails (no valid depth) at no more LiDAR points than RAFT-Stereo on RGB.
`real_pairs_claim` checks RAFT-Stereo on RGB against SGBM on real RGB pairs (the benchmark's EPE, at most 2x).
`demo_check` is what `--publish` stores beside the demo weights, which `tests/test_demo_weights.py` recomputes.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

from rgbnir_jax.contract import CONDITIONS
from rgbnir_jax.evaluation.figures import pyplot
from rgbnir_jax.evaluation.paper_tables import PAPER_RULE_KEY

__all__ = ["claims", "real_pairs_claim", "write_table", "write_figure", "demo_check", "LEARNED", "DARK"]

LEARNED = ("raft-rgb", "raft-learned", "feature-fusion")
SGBM_RIVALS = {"raft-rgb": ("sgbm-rgb",), "raft-learned": ("sgbm-learned",),
               "feature-fusion": ("sgbm-nir", "sgbm-channel-sum", "sgbm-learned")}
DARK = ("night", "dark-indoor")
LABELS = {"raft-rgb": "RAFT-Stereo on RGB", "raft-learned": "learned image fusion + RAFT-Stereo",
          "feature-fusion": "feature fusion", "sgbm-rgb": "SGBM on RGB", "sgbm-nir": "SGBM on NIR",
          "sgbm-channel-sum": "SGBM on the channel sum", "sgbm-learned": "SGBM on the learned fusion"}


def _epe(results: dict, condition: str, method: str):
    value = results.get(condition, {}).get(method, {}).get("disp_mae")
    return None if value is None or value != value else float(value)


def _paper_rule(results: dict, condition: str, method: str, key: str):
    value = results.get(condition, {}).get(method, {}).get(PAPER_RULE_KEY, {}).get(key)
    return None if value is None or value != value else float(value)


def _rmse(results: dict, condition: str, method: str):
    return _paper_rule(results, condition, method, "depth_rmse")


METRICS = {"EPE": _epe, "depth RMSE": _rmse}  # disparity EPE (px); depth RMSE at the LiDAR points (m, paper rule)


def claims(results: dict) -> dict:
    """{"claims": [{"claim", "condition", "metric", "holds", "values"}]} per claim, condition and metric
    (missing numbers: no), and the failures claim over all conditions."""
    out = []
    conditions = [c for c in CONDITIONS if c in results]
    for metric, value in METRICS.items():
        for method, rivals in SGBM_RIVALS.items():
            for c in conditions:
                ours = value(results, c, method)
                theirs = {r: value(results, c, r) for r in rivals if value(results, c, r) is not None}
                best = min(theirs.values()) if theirs else None
                out.append({"claim": f"{method} beats {' / '.join(rivals)}", "condition": c, "metric": metric,
                            "holds": ours is not None and best is not None and ours < best,
                            "values": {method: ours, **theirs}})
        for c in [c for c in DARK if c in results]:
            values = {m: value(results, c, m) for m in ("feature-fusion", "raft-learned", "raft-rgb")}
            v = list(values.values())
            out.append({"claim": "feature-fusion < raft-learned < raft-rgb", "condition": c, "metric": metric,
                        "holds": None not in v and v[0] < v[1] < v[2], "values": values})
    failures = {m: _paper_rule(results, "all", m, "depth_failures") for m in ("feature-fusion", "raft-rgb")}
    out.append({"claim": "feature-fusion fails at no more LiDAR points than raft-rgb", "condition": "all",
                "metric": "failures", "holds": None not in failures.values()
                and failures["feature-fusion"] <= failures["raft-rgb"], "values": failures})
    return {"claims": out}


def _fmt(value, digits: int = 2) -> str:
    return "-" if value is None or value != value else f"{value:.{digits}f}"


def write_table(out: pathlib.Path, results: dict, checked: dict, configs: dict, *, sequences: dict | None = None,
                real: tuple[dict, dict] | None = None) -> str:
    """Write `table.md` and `table.json` under `out`; returns the markdown.  `sequences`: {name: (results,
    claims)} of other sequences, summarised; `real`: (results, `real_pairs_claim`) on real RGB pairs."""
    conditions = [c for c in CONDITIONS if c in results]
    methods = [m for m in LABELS if m in results.get("all", {})]
    trained = ", ".join(f"{m} {c.num_steps} steps on {c.data.crop[0]} x {c.data.crop[1]} crops"
                        for m, c in configs.items())
    lines = ["# The paper's ordering in miniature", "",
             f"Trained here ({trained}); evaluated on the default sequence. Disparity EPE (px, lower is better) per "
             "condition, bad-1 / bad-3 (share of pixels off by 1 / 3 px or more), depth RMSE (m) at the LiDAR "
             "points under the paper's rule and the points without a valid depth (failures), over all.", "",
             "| method | " + " | ".join(conditions) + " | all | bad-1 | bad-3 | depth RMSE | failures |",
             "|---|" + "---:|" * (len(conditions) + 5)]
    for m in methods:
        a = results["all"][m]
        lines.append(f"| {LABELS[m]} | " + " | ".join(_fmt(_epe(results, c, m)) for c in conditions)
                     + f" | {_fmt(a.get('disp_mae'))} | {_fmt(a.get('disp_bad1'), 3)} | {_fmt(a.get('disp_bad3'), 3)}"
                     f" | {_fmt(_rmse(results, 'all', m), 3)} | {_fmt(_paper_rule(results, 'all', m, 'depth_failures'), 0)} |")
    lines += ["", *_claim_rows(checked["claims"])]
    for name, (other, other_claims) in (sequences or {}).items():
        lines += ["", f"## {name}", "", *_summary_rows(other), "", *_claim_rows(other_claims["claims"])]
    if real is not None:
        lines += ["", "## Real RGB pairs", "", *_real_rows(*real)]
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    extra = {"sequences": {n: {"results": r, **c} for n, (r, c) in (sequences or {}).items()},
             "real": None if real is None else {"results": real[0], **real[1]}}
    (out / "table.json").write_text(json.dumps({"results": results, **checked, **extra}, indent=1))
    return text


def _claim_rows(checked: list) -> list[str]:
    rows = ["| claim | condition | metric | holds | values |", "|---|---|---|---|---|"]
    for c in checked:
        values = ", ".join(f"{k} {_fmt(v)}" for k, v in c["values"].items())
        rows.append(f"| {c['claim']} | {c['condition']} | {c.get('metric', 'EPE')} | "
                    f"{'yes' if c['holds'] else 'no'} | {values} |")
    return rows


def _summary_rows(results: dict) -> list[str]:
    """EPE (px) and depth RMSE (m, paper rule) in the dark and over all, and the failed LiDAR points."""
    rows = ["| method | EPE night | EPE dark indoor | EPE all | RMSE night | RMSE dark indoor | RMSE all | failures |",
            "|---|" + "---:|" * 7]
    for m in [m for m in LABELS if m in results.get("all", {})]:
        cells = [_fmt(_epe(results, c, m)) for c in (*DARK, "all")] + [_fmt(_rmse(results, c, m))
                                                                          for c in (*DARK, "all")]
        failures = _paper_rule(results, "all", m, "depth_failures")
        rows.append(f"| {LABELS[m]} | " + " | ".join(cells) + f" | {_fmt(failures, 0)} |")
    return rows


REAL_METHODS = ("raft-rgb", "sgbm-rgb")
REAL_FACTOR = 2.0  # RAFT-Stereo's EPE on real pairs at most this many times SGBM's


def real_pairs_claim(results: dict) -> dict:
    """{"claims": [...]}: RAFT-Stereo on RGB within `REAL_FACTOR` x SGBM's benchmark EPE over all pairs."""
    epe = {m: results.get("all", {}).get(m, {}).get("bench_epe") for m in REAL_METHODS}
    ok = None not in epe.values() and epe["raft-rgb"] <= REAL_FACTOR * epe["sgbm-rgb"]
    return {"claims": [{"claim": f"raft-rgb EPE <= {REAL_FACTOR:g} x sgbm-rgb's", "condition": "all",
                        "metric": "benchmark EPE", "holds": bool(ok), "values": epe}]}


def _real_rows(results: dict, checked: dict) -> list[str]:
    rows = ["| method | frames | EPE (px, non-occluded) | bad-2 | EPE (all pixels) |", "|---|---:|---:|---:|---:|"]
    for m in REAL_METHODS:
        a = results.get("all", {}).get(m, {})
        rows.append(f"| {LABELS[m]} | {a.get('frames', 0)} | {_fmt(a.get('bench_epe'))} | "
                    f"{_fmt(a.get('bench_bad'), 3)} | {_fmt(a.get('bench_epe_all'))} |")
    return rows + ["", *_claim_rows(checked["claims"])]


def _curve(path: pathlib.Path) -> tuple[list[int], list[float]]:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []
    rows = [r for r in rows if r.get("epe") is not None]
    return [r["step"] for r in rows], [r["epe"] for r in rows]


def write_figure(out: pathlib.Path, results: dict, metrics_files: dict) -> pathlib.Path:
    """`ordering.png`: the three trainings' EPE over their steps, and the EPE per condition of every method."""
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2))
    for model, path in metrics_files.items():
        steps, epe = _curve(pathlib.Path(path))
        left.plot(steps, epe, label=model)
    left.set(xlabel="step", ylabel="training EPE (px)", yscale="log", title="training")
    left.legend()
    conditions = [c for c in CONDITIONS if c in results]
    methods = [m for m in LABELS if m in results.get("all", {})]
    width = 0.8 / max(len(methods), 1)
    for i, m in enumerate(methods):
        values = [_epe(results, c, m) or np.nan for c in conditions]
        right.bar(np.arange(len(conditions)) + i * width, values, width, label=LABELS[m],
                  hatch="//" if m.startswith("sgbm") else None)
    right.set_xticks(np.arange(len(conditions)) + 0.4 - width / 2, conditions)
    right.set(ylabel="disparity EPE (px)", title="default evaluation sequence")
    right.legend(fontsize=7)
    fig.tight_layout()
    path = out / "ordering.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


CHECK_FRAMES = ("night-000",)  # the frame the weights test recomputes (tests/test_demo_weights.py)
CHECK_METHODS = LEARNED


def demo_check(records: list[dict], results: dict, sequence: dict, *, made_by: str) -> dict:
    """`checkpoints/demo/check.json`: the learned methods' EPE per condition (the README's table, from `results`)
    and on `CHECK_FRAMES` (from the per-frame `records`); `sequence`: the `ProceduralSequence` arguments."""
    frames = {}
    for r in records:
        if r.get("kind") == "result" and r["frame_id"] in CHECK_FRAMES and r["method"] in CHECK_METHODS:
            stats = r["disparity"]
            frames.setdefault(r["frame_id"], {})[r["method"]] = stats["sum_abs"] / stats["n"]
    table = {m: {c: _epe(results, c, m) for c in (*CONDITIONS, "all") if _epe(results, c, m) is not None}
             for m in CHECK_METHODS if m in results.get("all", {})}
    return {"made_by": made_by, "sequence": sequence, "metric": "disparity EPE (px)", "frames": frames,
            "table": table}
