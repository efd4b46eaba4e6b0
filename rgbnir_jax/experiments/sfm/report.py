"""The structure-from-motion experiment's outputs: a table per condition and the picture of the sparse clouds.

    OUT/<condition>/table.json   {"condition", "source", "setup", "columns": ROW_KEYS, "rows": [row, ...]}
    OUT/<condition>/table.md     the same rows as a markdown table under a one-line caption
    OUT/results.md               every condition's table, one after the other
    OUT/sparse_clouds.png        rows = conditions, columns = inputs: each sparse cloud seen from above (x, z)

A missing value (no points, no true path) is null in JSON and "-" in markdown; the position error reads
"0.0160 (5 of 5)", or "n/a (3 of 5 registered)" when too few cameras were registered.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

from rgbnir_jax.evaluation.figures import pyplot
from rgbnir_jax.experiments.sfm.metrics import ROW_KEYS, SparseModel, apply_similarity, umeyama

__all__ = ["MARKDOWN_HEADER", "position_cell", "markdown_table", "write_table", "write_results", "plot_clouds"]

MARKDOWN_HEADER = ("input", "registered / images", "3-D points", "mean track length", "mean reprojection error (px)",
                   "camera-position error (m)")


def _cell(value, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def position_cell(row: dict) -> str:
    """The position error with the registered share beside it; "n/a (k of n registered)" when too few were."""
    share = f"{row['registered']} of {row['images']}"
    if row["aligned_cameras"] is None:
        return "-"  # no true path
    if row["position_error_m"] is None:
        return f"n/a ({share} registered)"
    return f"{row['position_error_m']:.4f} ({share})"


def markdown_table(rows: list[dict]) -> str:
    """The rows (`ROW_KEYS` dicts) as a markdown table with `MARKDOWN_HEADER`."""
    lines = ["| " + " | ".join(MARKDOWN_HEADER) + " |", "|" + "---|" * len(MARKDOWN_HEADER)]
    for row in rows:
        cells = (row["input"], f"{row['registered']} / {row['images']}", str(row["points"]),
                 _cell(row["mean_track_length"], 2), _cell(row["mean_reprojection_error_px"], 3),
                 position_cell(row))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _caption(table: dict) -> str:
    return f"**{table['condition']}** ({table['source']}; {table['setup']})"


def write_table(out_dir, table: dict) -> pathlib.Path:
    """Write `table` (keys condition, source, setup, rows) as OUT/<condition>/table.json and table.md."""
    for row in table["rows"]:
        missing = [k for k in ROW_KEYS if k not in row]
        if missing:
            raise ValueError(f"table rows must have {ROW_KEYS}, row {row.get('input')!r} lacks {missing}")
    folder = pathlib.Path(out_dir) / table["condition"]
    folder.mkdir(parents=True, exist_ok=True)
    payload = dict(table, columns=list(ROW_KEYS))
    (folder / "table.json").write_text(json.dumps(payload, indent=2) + "\n")
    (folder / "table.md").write_text(_caption(table) + "\n\n" + markdown_table(table["rows"]))
    return folder


def write_results(out_dir, tables: list[dict]) -> pathlib.Path:
    """OUT/results.md: every table with its caption."""
    path = pathlib.Path(out_dir) / "results.md"
    path.write_text("\n".join(_caption(t) + "\n\n" + markdown_table(t["rows"]) for t in tables))
    return path


def _top_view(model: SparseModel, truth: np.ndarray | None):
    """Points and centres in the true frame when a true path is known (Sim(3) on the centres), else as is."""
    points, centres = model.points, model.centres
    if truth is not None and len(centres) >= 3:
        similarity = umeyama(centres, truth)
        points, centres = apply_similarity(similarity, points), apply_similarity(similarity, centres)
    return points, centres


def plot_clouds(path, clouds: dict, truths: dict) -> pathlib.Path:
    """Draw the sparse clouds (condition -> {input: SparseModel}) side by side from above (x, z; in the true frame
    after the Sim(3) alignment where `truths` gives the registered images' (R, 3) true centres), the camera
    centres in red and the true path in black, as the PNG `path`."""
    plt = pyplot()
    conditions = list(clouds)
    inputs = list(dict.fromkeys(name for row in clouds.values() for name in row))
    fig, axes = plt.subplots(len(conditions), len(inputs), figsize=(2.1 * len(inputs), 2.3 * len(conditions)),
                             squeeze=False)
    for r, condition in enumerate(conditions):
        for c, name in enumerate(inputs):
            ax = axes[r][c]
            ax.set_xticks([]), ax.set_yticks([])
            if r == 0:
                ax.set_title(name, fontsize=8)
            if c == 0:
                ax.set_ylabel(condition, fontsize=8)
            model = clouds[condition].get(name)
            if model is None or not len(model.image_names):
                ax.text(0.5, 0.5, "no model", ha="center", va="center", fontsize=7, transform=ax.transAxes)
                continue
            truth = truths[condition].get(name)
            points, centres = _top_view(model, truth)
            if len(points):
                low, high = np.percentile(points, 2, axis=0), np.percentile(points, 98, axis=0)
                keep = np.all((points >= low) & (points <= high), axis=1)
                ax.scatter(points[keep, 0], points[keep, 2], s=0.8, c="tab:blue", linewidths=0)
            if truth is not None:
                ax.plot(truth[:, 0], truth[:, 2], "k-", lw=0.6)
            ax.plot(centres[:, 0], centres[:, 2], "r.", ms=2)
            ax.text(0.02, 0.98, f"{len(model.image_names)} img, {len(model.points)} pts", fontsize=6,
                    va="top", transform=ax.transAxes)
            ax.set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
