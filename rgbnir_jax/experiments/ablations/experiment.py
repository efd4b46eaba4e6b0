"""`python -m rgbnir_jax.experiments.ablations schedules|fusions|encoder [--quick] [--out DIR]`: the paper's
ablations, each variant trained with a small stated budget and evaluated, tabled beside the paper's numbers.

Each variant (`variants.py`) trains with `training.loop.train` on procedural scenes and is evaluated by
`evaluation.runner.evaluate` on a held-out `ProceduralSequence`.  Files under `--out` (default
`out/ablations/<ablation>`, one writer at a time):
- `ablation.json`: the ablation, the budget and every variant's resolved config; a rerun with other settings is
  refused naming what differs, unless `--fresh` (removes what this command wrote); new variants are added.
- `<variant>/work/` (the training run), `model.npz`, `eval/` (both resume), `result.json` (written last: a
  variant that has it is neither retrained nor re-evaluated).
- `table.md`, `table.json`: a row per variant, then the paper's rows not run here; ours beside the paper's
  under the paper's depth rule (a `--quick` run's table says it is a smoke run and has no paper column).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import shutil
import sys
import time

from tqdm import tqdm

from rgbnir_jax.cli import run_command
from rgbnir_jax.evaluation.methods import MethodRunner, select_methods
from rgbnir_jax.evaluation.paper_numbers import SUPPLEMENT_METRICS
from rgbnir_jax.evaluation.paper_tables import PAPER_RULE_KEY
from rgbnir_jax.evaluation.report import aggregate
from rgbnir_jax.evaluation.runner import evaluate
from rgbnir_jax.evaluation.sequence import ProceduralSequence
from rgbnir_jax.experiments.ablations import variants as av
from rgbnir_jax.experiments.recorded import config_settings, differences
from rgbnir_jax.files.atomic import write_atomically
from rgbnir_jax.files.folder_lock import hold_folder
from rgbnir_jax.inference.loading import load_feature_fusion_model
from rgbnir_jax.training.config_file import load_config
from rgbnir_jax.training.extract import extract
from rgbnir_jax.training.loop import train

STATE_FILE, RESULT_FILE = "ablation.json", "result.json"
PAPER_RULE_LABEL = "the paper's depth rule: MAE (m) / RMSE (m) / delta1 / delta2 / delta3"
PAPER_RULE_NOTE = ("depth at the LiDAR-like points with no depth cap, points where the prediction has no valid "
                   "depth left out and counted in 'failed points', as the paper scores (rgbnir_jax/evaluation/"
                   "metrics.py); '-' for variants evaluated before those numbers were kept (--fresh reruns them).")
PROG = "python -m rgbnir_jax.experiments.ablations"


def variant_config(variant: av.Variant, budget: av.Budget, base: str | pathlib.Path = av.BASE_CONFIG,
                   progress: bool = True):
    """The training config of `variant`: the base recipe, `budget`, then the variant's one change."""
    c = load_config(base)
    av.apply_budget(c, budget)
    variant.apply(c)
    c.progress = progress
    return c


def prepare_out(out: pathlib.Path, state: dict, fresh: bool) -> None:
    """Check `out/ablation.json` against `state` ({ablation, budget, variants: {name: config}}), then write it;
    ValueError (nothing changed) when `out` holds results made with other settings and not `fresh`."""
    path = out / STATE_FILE
    state = json.loads(json.dumps(state))  # as it is read back (tuples as lists)
    if fresh:
        for name in (json.loads(path.read_text()).get("variants", {}) if path.exists() else {}):
            shutil.rmtree(out / name, ignore_errors=True)
        for name in (STATE_FILE, "table.md", "table.json"):
            (out / name).unlink(missing_ok=True)
    recorded = {}
    if path.exists():
        old = json.loads(path.read_text())
        diffs = differences({k: old.get(k) for k in ("ablation", "budget")},
                             {k: state[k] for k in ("ablation", "budget")})
        recorded = old.get("variants", {})
        for name in sorted(set(recorded) & set(state["variants"])):
            diffs += differences(recorded[name], state["variants"][name], f"{name}.")
        if diffs:
            shown = "; ".join(diffs[:3]) + (f"; and {len(diffs) - 3} more" if len(diffs) > 3 else "")
            raise ValueError(f"out: {out} holds results made with other settings ({shown}); pass --fresh to "
                             "start over, or another --out")
    write_atomically(path, json.dumps({**state, "variants": {**recorded, **state["variants"]}}, indent=1))


def _last_metrics(work: pathlib.Path) -> dict:
    lines = (work / "metrics.jsonl").read_text().splitlines() if (work / "metrics.jsonl").exists() else []
    return json.loads(lines[-1]) if lines else {}


def run_variant(folder: pathlib.Path, variant: av.Variant, config, budget: av.Budget, *, progress: bool) -> dict:
    """Train (or resume) and evaluate one variant in `folder`; returns and writes its `result.json`."""
    work, start = folder / "work", time.perf_counter()
    if not (work / "checkpoints" / str(budget.steps)).is_dir():  # the final checkpoint: training is done
        train(config, work)
    model_path = extract(work, folder / "model.npz", overwrite=True)
    model = load_feature_fusion_model(str(model_path))
    sequence = ProceduralSequence(budget.eval_frames, budget.eval_size, seed=budget.eval_seed,
                                  conditions=budget.eval_conditions, geometry="toy")  # the scenes it trains on
    runner = MethodRunner({"feature_fusion": model}, feature_fusion_iters=budget.eval_iters)
    records = evaluate(sequence, runner, select_methods("feature-fusion"), folder / "eval",
                       identity=sequence.describe(), progress=progress, say=lambda line: print(line, file=sys.stderr))
    table = aggregate(records)
    result = {"variant": variant.name, "describe": variant.describe,
              "all": table["all"]["feature-fusion"],
              "conditions": {c: t["feature-fusion"] for c, t in table.items() if c != "all"},
              "train": {k: _last_metrics(work).get(k) for k in ("step", "loss", "epe")},
              "seconds": round(time.perf_counter() - start, 1)}
    write_atomically(folder / RESULT_FILE, json.dumps(result, indent=1))  # a torn one would block the rerun
    return result


def _fmt(value, scale: float = 1.0, digits: int = 3) -> str:
    return "-" if value is None or value != value else f"{value * scale:.{digits}f}"


def table_rows(ablation: str, results: list[dict], *, paper: bool = True) -> list[dict]:
    """The table's rows: one per variant run (`paper`: the paper's {metric: value} or None; `paper_rule`: ours
    under the paper's depth rule, None for results made before it was kept; `depth_rmse_m` under the 80 m cap;
    EPE, bad-3), then, with `paper`, one per row of the paper's table not run here."""
    rows = [{"variant": r["variant"], "changes": r["describe"],
             "paper": av.PAPER[ablation].get(r["variant"]) if paper else None,
             "paper_rule": r["all"].get(PAPER_RULE_KEY),
             "depth_rmse_m": r["all"].get("depth_rmse"), "epe_px": r["all"].get("disp_mae"),
             "bad3": None if r["all"].get("disp_lt3") is None else 1.0 - r["all"]["disp_lt3"],
             "epe_by_condition": {c: v.get("disp_mae") for c, v in r["conditions"].items()},
             "train_steps": r["train"].get("step"), "train_epe_px": r["train"].get("epe")} for r in results]
    run = {r["variant"] for r in results}
    rows += [{"variant": name, "changes": "not run here (a row of the paper's table)", "paper": values,
              "paper_rule": None, "depth_rmse_m": None, "epe_px": None, "bad3": None, "epe_by_condition": {},
              "train_steps": None, "train_epe_px": None}
             for name, values in (av.PAPER[ablation].items() if paper else ()) if name not in run]
    return rows


def _depth_cells(values: dict | None) -> str:
    """MAE / RMSE / delta1 / delta2 / delta3 of `values` (4 decimals, the paper's), "-" without them."""
    if not values:
        return "-"
    return " / ".join(_fmt(values.get(k), digits=4) for k in SUPPLEMENT_METRICS)


def caption(budget: av.Budget) -> list[str]:
    """The lines above the table: what was trained and scored (and, for a smoke run, that it is one)."""
    conditions = ", ".join(budget.eval_conditions)
    ours = (f"Ours: each variant trained {budget.steps} steps (batch {budget.batch}, crops {budget.crop[0]}x"
            f"{budget.crop[1]}, {budget.train_iters} iterations) on procedural scenes from "
            f"{av.BASE_CONFIG.relative_to(av.REPO)}, evaluated with {budget.eval_iters} iterations on "
            f"{budget.eval_frames} held-out procedural scene(s) under each of {len(budget.eval_conditions)} "
            f"condition(s) ({conditions}; {budget.eval_size[0]}x{budget.eval_size[1]}, seed {budget.eval_seed}).")
    if budget.smoke:
        return [f"**Smoke run (--quick, {budget.steps} training steps): it tests the driver; its numbers measure "
                "nothing and are not comparable to the paper's, whose column is left out.**", "", ours]
    return [ours + " The paper's column is its real test set (reference-notes.md section 6); '-' where the "
            "notes give no number."]


def write_table(out: pathlib.Path, ablation: str, budget: av.Budget, rows: list[dict]) -> str:
    """Write `table.md` and `table.json`; returns the markdown."""
    conditions = list(budget.eval_conditions)
    # beside the paper's column, ours are under the paper's depth rule (no cap): never under the 80 m cap
    depth = ["ours: depth RMSE (m)"] if budget.smoke else [av.PAPER_LABEL, f"ours, {PAPER_RULE_LABEL}",
                                                           "ours: failed points"]
    header = ["variant", "changes", *depth, "ours: EPE (px)", "ours: bad-3 (%)",
              f"ours: EPE {' / '.join(conditions)} (px)"]
    rule = [] if budget.smoke else [f"Ours beside the paper's: {PAPER_RULE_NOTE}", ""]
    lines = [f"# Ablation: {ablation}", "", *caption(budget), "", *rule, "| " + " | ".join(header) + " |",
             "|" + "---|" * len(header)]
    for r in rows:
        by = " / ".join(_fmt(r["epe_by_condition"].get(c), digits=2) for c in conditions)
        ours = r.get("paper_rule") or {}
        failed = f"{ours.get('depth_failures', 0)} of {ours['depth_points']}" if ours.get("depth_points") else "-"
        cells = [_fmt(r["depth_rmse_m"])] if budget.smoke else [_depth_cells(r["paper"]), _depth_cells(ours), failed]
        cells = [r["variant"], r["changes"], *cells, _fmt(r["epe_px"]), _fmt(r["bad3"], 100, 1), by]
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    (out / "table.json").write_text(json.dumps({"ablation": ablation, "budget": dataclasses.asdict(budget),
                                                "smoke": budget.smoke,
                                                "paper_label": None if budget.smoke else av.PAPER_LABEL,
                                                "rows": rows}, indent=1))
    return text


def run(ablation: str, out, *, quick: bool = False, names: list[str] | None = None, fresh: bool = False,
        progress: bool = True, base: str | pathlib.Path = av.BASE_CONFIG) -> list[dict]:
    """Run ablation `ablation` into `out` (module doc); returns the table's rows."""
    known = av.variants(ablation)
    budget = av.QUICK_BUDGET if quick else av.DEFAULT_BUDGET
    wanted = names or (list(av.QUICK_VARIANTS[ablation]) if quick else [v.name for v in known])
    unknown = [n for n in wanted if n not in {v.name for v in known}]
    if unknown:
        raise ValueError(f"variants: {unknown[0]!r} is not a variant of {ablation}; known: "
                         f"{', '.join(v.name for v in known)}")
    chosen = [v for v in known if v.name in wanted]
    configs = {v.name: variant_config(v, budget, base, progress) for v in chosen}
    out = pathlib.Path(out)
    with hold_folder(out, "ablations"):
        prepare_out(out, {"ablation": ablation, "budget": dataclasses.asdict(budget),
                          "variants": {n: config_settings(c) for n, c in configs.items()}}, fresh)
        results = []
        for v in tqdm(chosen, desc=ablation, unit="variant", disable=not progress, dynamic_ncols=True):
            done = out / v.name / RESULT_FILE
            if done.exists():
                print(f"{v.name}: done earlier, {done} reused", file=sys.stderr)
                results.append(json.loads(done.read_text()))
                continue
            results.append(run_variant(out / v.name, v, configs[v.name], budget, progress=progress))
        rows = table_rows(ablation, results, paper=not budget.smoke)
        print(write_table(out, ablation, budget, rows))
    return rows


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("ablation", choices=av.ABLATIONS)
    p.add_argument("--out", default=None, help="output folder (default out/ablations/<ablation>)")
    p.add_argument("--quick", action="store_true", help="a smoke test: 2 variants, 2 steps, 32x48 crops, one "
                   "scene per condition; its table is marked as a smoke run, without the paper's column")
    p.add_argument("--variants", default="", help="comma-separated variant names (default: all; --quick: 2)")
    p.add_argument("--config", default=str(av.BASE_CONFIG), help="the base recipe (default %(default)s)")
    p.add_argument("--fresh", action="store_true", help="discard what an earlier run wrote into --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--debug", action="store_true", help="full tracebacks")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    out = args.out or f"out/ablations/{args.ablation}"
    names = [n.strip() for n in args.variants.split(",") if n.strip()] or None

    def body() -> int:
        run(args.ablation, out, quick=args.quick, names=names, fresh=args.fresh, progress=not args.no_progress,
            base=args.config)
        return 0
    return run_command(PROG, body, debug=args.debug,
                       interrupted=lambda: f"rerun the same command to resume into {out}")

