"""The ordering experiment's claims, table and figure (`experiment.py` runs the models).

`claims(results)` checks, in disparity EPE on `evaluation.report.aggregate`'s table:
1. each learned method beats SGBM on the same input in every lighting condition (RAFT-Stereo on RGB against
   SGBM on RGB, on the learned fusion against SGBM on it, the feature fusion against the best SGBM on an input
   made from both sensors: NIR, channel sum, learned fusion);
2. in the dark (night, dark indoor): feature fusion < learned image fusion < RAFT-Stereo on RGB, the paper's
   ordering (Table 1, depth RMSE 6.747 < 7.567 < 8.943 m).
`demo_check` is what `--publish` stores beside the demo weights, which `tests/test_demo_weights.py` recomputes.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

from rgbnir_jax.contract import CONDITIONS
from rgbnir_jax.evaluation.figures import pyplot

__all__ = ["claims", "write_table", "write_figure", "demo_check", "LEARNED", "DARK"]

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


def claims(results: dict) -> dict:
    """{"claims": [{"claim", "condition", "holds", "values"}]} per claim and condition (missing numbers: no)."""
    out = []
    conditions = [c for c in CONDITIONS if c in results]
    for method, rivals in SGBM_RIVALS.items():
        for c in conditions:
            ours = _epe(results, c, method)
            theirs = {r: _epe(results, c, r) for r in rivals if _epe(results, c, r) is not None}
            best = min(theirs.values()) if theirs else None
            out.append({"claim": f"{method} beats {' / '.join(rivals)}", "condition": c,
                        "holds": ours is not None and best is not None and ours < best,
                        "values": {method: ours, **theirs}})
    for c in [c for c in DARK if c in results]:
        values = {m: _epe(results, c, m) for m in ("feature-fusion", "raft-learned", "raft-rgb")}
        v = list(values.values())
        out.append({"claim": "feature-fusion < raft-learned < raft-rgb", "condition": c,
                    "holds": None not in v and v[0] < v[1] < v[2], "values": values})
    return {"claims": out}


def _fmt(value, digits: int = 2) -> str:
    return "-" if value is None or value != value else f"{value:.{digits}f}"


def write_table(out: pathlib.Path, results: dict, checked: dict, configs: dict) -> str:
    """Write `table.md` and `table.json` under `out`; returns the markdown."""
    conditions = [c for c in CONDITIONS if c in results]
    methods = [m for m in LABELS if m in results.get("all", {})]
    trained = ", ".join(f"{m} {c.num_steps} steps on {c.data.crop[0]} x {c.data.crop[1]} crops"
                        for m, c in configs.items())
    lines = ["# The paper's ordering in miniature", "",
             f"Trained here ({trained}); evaluated on the default sequence. Disparity EPE (px, lower is better) per "
             "condition, bad-1 / bad-3 (share of pixels off by 1 / 3 px or more) and depth RMSE (m) over all.", "",
             "| method | " + " | ".join(conditions) + " | all | bad-1 | bad-3 | depth RMSE |",
             "|---|" + "---:|" * (len(conditions) + 4)]
    for m in methods:
        a = results["all"][m]
        lines.append(f"| {LABELS[m]} | " + " | ".join(_fmt(_epe(results, c, m)) for c in conditions)
                     + f" | {_fmt(a.get('disp_mae'))} | {_fmt(a.get('disp_bad1'), 3)} | {_fmt(a.get('disp_bad3'), 3)}"
                     f" | {_fmt(a.get('depth_rmse'), 3)} |")
    lines += ["", "| claim | condition | holds | EPE (px) |", "|---|---|---|---|"]
    for c in checked["claims"]:
        values = ", ".join(f"{k} {_fmt(v)}" for k, v in c["values"].items())
        lines.append(f"| {c['claim']} | {c['condition']} | {'yes' if c['holds'] else 'no'} | {values} |")
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    (out / "table.json").write_text(json.dumps({"results": results, **checked}, indent=1))
    return text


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
