"""The paper's whole tables (`paper_numbers`) beside this project's numbers, under the paper's depth rule.

Only on the released real test data (`paper_comparison`); beside any other data the tables are left out and
the report says why.  This run's cells are always under the paper's rule (no cap; failed predictions left out
of the errors and counted apart: `metrics`), read from each method's `PAPER_RULE_KEY` entry of `results.json`,
so a capped number never stands beside the paper's; records without the no-cap statistics read "-" and the
report says to rerun with `--fresh`.  Each table keeps every row the paper gives ("-" where it did not run
here); the printed summary (`summary_text`) shows only the rows of the methods run.
"""

from __future__ import annotations

import h5py

from rgbnir_jax.data.released import ReleasedDataset

from . import metrics, paper_numbers
from .methods import METHODS
from .paper_numbers import PaperTable

PAPER_RULE_KEY = "paper_rule"
PAPER_ONLY = ("map", "map_supplement")  # metrics eval.py does not measure
RULE = ("the paper's depth rule: " + metrics.depth_rule(None).replace(" (the paper's rule)", ""))


def paper_comparison(dataset) -> tuple[bool, str]:
    """(whether the paper's tables belong beside results on `dataset`, why): True only for a `ReleasedDataset`
    (possibly behind wrappers with a `.dataset`) whose HDF5 files carry nothing this project's capture writer adds
    (`calibration/lidar_to_left`, a frame's `clock_correction_ns`) and no rendered `disparity/gt`.  The paper's
    test split is not marked in the files: released training sequences pass too."""
    count = len(dataset)
    while not isinstance(dataset, ReleasedDataset) and hasattr(dataset, "dataset"):
        dataset = dataset.dataset
    if not isinstance(dataset, ReleasedDataset):
        kind = getattr(dataset, "benchmark", None) or type(dataset).__name__
        return False, f"not the released real data ({kind}): the paper's numbers are for its real test set"
    by_file: dict = {}
    for _, fid, h5_path in dataset.frames[:count]:
        by_file.setdefault(h5_path, []).append(fid)
    for h5_path, fids in by_file.items():
        try:
            with h5py.File(h5_path, "r") as f:
                if "lidar_to_left" in f["calibration"].attrs:
                    return False, (f"a capture of this project's rig ({h5_path} has calibration/lidar_to_left), "
                                   "not the released real data the paper's numbers are for")
                if any("clock_correction_ns" in f[f"frame/{fid}"].attrs for fid in fids):
                    return False, (f"a capture of this project's rig ({h5_path} has the capture writer's "
                                   "clock_correction_ns), not the released real data the paper's numbers are for")
                if any(f"frame/{fid}/disparity/gt" in f for fid in fids):
                    return False, (f"rendered synthetic frames ({h5_path} has disparity/gt), not the released "
                                   "real data the paper's numbers are for")
        except (OSError, KeyError, RuntimeError) as err:  # a damaged file: the comparison is not made
            return False, f"{h5_path} could not be checked ({type(err).__name__}: {err})"
    return True, "the released real data (the released layout, real captures of the authors' rig)"


def _fmt(value, digits: int) -> str:
    return "-" if value is None or value != value else f"{value:.{digits}f}"


def _label(name: str) -> str:
    return METHODS[name].label if name in METHODS else name


def paper_rule_values(results: dict, condition: str, name: str) -> dict | None:
    """This run's numbers for `name` in `condition` under the paper's rule, or None (not run, or older records)."""
    return results.get(condition, {}).get(name, {}).get(PAPER_RULE_KEY)


def table_rows(table: PaperTable, results: dict, *, names=None, short: bool = False
               ) -> tuple[list[str], list[list[str]]]:
    """Header and rows of `table` beside `results` ({condition: {name: values}}): a row per name of `names`
    (default every row of the paper's table); per metric this run's value under the paper's rule and the paper's
    (mAP: the paper's only), then this run's failed points ("k of n").  `short`: terse headers for the terminal."""
    header = ["method"]
    for metric in table.metrics:
        if short:
            name = paper_numbers.SHORT_NAMES[metric]
            header += [f"{name} paper"] if metric in PAPER_ONLY else [name, "paper"]
            continue
        name = paper_numbers.METRIC_NAMES[metric]
        header += [f"{name}: paper"] if metric in PAPER_ONLY else [f"{name}: this run", f"{name}: paper"]
    header.append("failed" if short else "failed points: this run")
    rows = []
    for name in table.rows if names is None else names:
        ours = paper_rule_values(results, table.condition, name) or {}
        paper = table.rows.get(name, {})
        row = [_label(name)]
        for metric in table.metrics:
            mine = [] if metric in PAPER_ONLY else [_fmt(ours.get(metric), table.digits)]
            row += mine + [_fmt(paper.get(metric), table.digits)]
        points = ours.get("depth_points")
        row.append(f"{ours.get('depth_failures', 0)} of {points}" if points else "-")
        rows.append(row)
    return header, rows


def _ran(results: dict, condition: str) -> set[str]:
    return set(results.get(condition, {}))


def _missing(table: PaperTable, results: dict) -> str:
    """Why this run's column of `table` is empty for the methods it ran, or ""."""
    if table.condition not in results:
        return f"this run has no '{table.condition}' frames"
    values = [results[table.condition][n] for n in table.rows if n in _ran(results, table.condition)]
    if any(v.get("depth_points") and PAPER_RULE_KEY not in v for v in values):
        return ("some records were made before the numbers under the paper's rule were kept: rerun with --fresh "
                "to have them")
    if values and not any(v.get("depth_points") for v in values):
        return "its frames have no LiDAR points to score depth at"
    return ""


def markdown(results: dict) -> list[str]:
    """The lines of results.md's section of the paper's tables (every row of each)."""
    lines = ["## The paper's tables beside this run", "",
             f"- {RULE}; this run's numbers in these tables are under that rule, whatever the tables above use.",
             "- '-' where a method did not run here (the paper's other baselines never run: no weights).", ""]
    for table in paper_numbers.EVAL_TABLES:
        header, rows = table_rows(table, results)
        why = _missing(table, results)
        lines += [f"### {table.title}", "", f"Source: {table.source}. {table.note}"
                  + (f" This run: {why}." if why else ""), "",
                  "| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows] + [""]
    return lines


def csv_rows(results: dict) -> list[list[str]]:
    """Rows `paper:<table>, method, condition, metric, this run, paper` of every cell of the paper's tables."""
    out = []
    for table in paper_numbers.EVAL_TABLES:
        for name, paper in table.rows.items():
            ours = paper_rule_values(results, table.condition, name) or {}
            for metric in table.metrics:
                mine = "" if metric in PAPER_ONLY else _fmt(ours.get(metric), table.digits)
                out.append([f"paper:{table.key}", _label(name), table.condition, metric, mine,
                            _fmt(paper.get(metric), table.digits)])
    return out


def _aligned(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    return ["  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
            for r in [header] + rows]


def summary_text(results: dict) -> str:
    """The printed comparison: each of the paper's tables with a row of the methods run here, under the
    paper's rule, or one line saying the paper reports none of them."""
    lines = [f"\nthe paper's tables ({paper_numbers.PAPER}, released real test set) beside this run, each metric "
             "this run's then the paper's, under the paper's depth rule (no cap; LiDAR points where the prediction "
             "has no valid depth left out of the errors and counted in 'failed'):"]
    shown = 0
    for table in paper_numbers.EVAL_TABLES:
        names = [n for n in table.rows if n in _ran(results, table.condition)]
        if not names:
            continue
        shown += 1
        header, rows = table_rows(table, results, names=names, short=True)
        lines += [f"\n{table.title}:"] + _aligned(header, rows)
    if not shown:
        lines.append("  the paper reports none of the methods run here in these conditions (its whole tables: "
                     "results.md)")
    return "\n".join(lines)
