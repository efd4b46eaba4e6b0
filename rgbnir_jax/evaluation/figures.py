"""Pictures of an evaluation (matplotlib, Agg backend, PNG under `out/`).

- `figure_<condition>.png`: the condition's figure frame (the runner's `figdata/`) on a grid of equal panels:
  the left RGB, NIR, each fused input and the ground truth; then each method's disparity with its |error|
  (`magma`, 0..5 px) in the panel below.  Every disparity panel shares one colour map (`turbo`) and one range
  (`display.disparity_range`); pixels without a value are grey; sparse ground truth is drawn as discs.
- `metrics.png`: a bar chart per metric, bars grouped by method, one colour per condition (and `all`).
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from .display import disc_owners, disparity_range, is_sparse, spread
from .methods import INPUT_LABELS, METHODS
from .report import TABLE_METRICS
from .resume import FIGDATA

ERROR_MAX_PX = 5.0
BAR_METRICS = ("bench_epe", "bench_bad", "depth_rmse", "depth_mae", "delta1", "depth_fail", "disp_mae", "disp_rmse",
               "disp_lt1", "disp_lt3", "disp_lt5")
DPI = 110
PANEL_AREA_IN2 = 3.2  # each image panel's area in square inches (about 2.1 x 1.5 in at 4:3)
TITLE_IN, MARGIN_IN, COLOURBAR_IN = 0.24, 0.45, 0.7
FIGURE_ASPECT = 1.6  # the width / height grid_columns aims for
SHORT_ROW_COST = 0.6
DISC_DISPLAY_PX = 5.0  # a sparse point's diameter on the picture
NO_VALUE = "0.3"  # the grey of pixels without a value


def pyplot():
    """matplotlib's pyplot on the Agg backend, imported when the first figure is drawn (a slow import that
    a command need not pay before its first frame)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def panel_size(image_shape) -> tuple[float, float]:
    """(width, height) in inches of one panel showing an (H, W, ...) image: `PANEL_AREA_IN2` at its aspect."""
    h, w = image_shape[:2]
    aspect = w / max(h, 1)
    return math.sqrt(PANEL_AREA_IN2 * aspect), math.sqrt(PANEL_AREA_IN2 / aspect)


def grid_columns(sections: list[int], panel_wh: tuple[float, float]) -> int:
    """Columns of a grid of sections of `sections[i]` panels each, each section starting a new row: the count
    with the lowest cost, the share of empty cells plus half the |log| of the figure's width / height over
    `FIGURE_ASPECT` (panels of `panel_wh` inches) plus `SHORT_ROW_COST` per section whose last row is less than
    half full."""
    sections = [n for n in sections if n > 0]
    best = None
    for cols in range(1, max(sections, default=1) + 1):
        rows = sum(math.ceil(n / cols) for n in sections)
        empty = (rows * cols - sum(sections)) / (rows * cols)
        width, height = figure_size(cols, rows, panel_wh)
        short = sum(1 for n in sections if n % cols and n % cols < cols / 2)
        cost = empty + 0.5 * abs(math.log(width / height / FIGURE_ASPECT)) + SHORT_ROW_COST * short
        if best is None or cost < best[0]:
            best = (cost, cols)
    return best[1]


def figure_size(cols: int, rows: int, panel_wh: tuple[float, float]) -> tuple[float, float]:
    """(width, height) in inches of a grid of `cols` x `rows` panels with their titles and the colour bars."""
    return cols * panel_wh[0] + COLOURBAR_IN + MARGIN_IN, rows * (panel_wh[1] + TITLE_IN) + MARGIN_IN


def _inputs(folder: pathlib.Path) -> list[tuple[np.ndarray, str, str]]:
    """(image, title, kind) of the RGB, NIR and fused inputs in a figure folder (`figure_panels`)."""
    inputs = [(np.load(folder / "rgb.npy"), "RGB (left)", "image")]
    if (folder / "nir.npy").exists():  # the RGB benchmarks have no NIR
        nir = np.load(folder / "nir.npy")
        inputs.append((nir[..., 0] if nir.ndim == 3 else nir, "NIR (left)", "gray"))
    inputs += [(np.clip(np.load(folder / f"input_{i}.npy"), 0, 255).astype(np.uint8), INPUT_LABELS[i], "image")
               for i in INPUT_LABELS if (folder / f"input_{i}.npy").exists()]
    return inputs


def figure_panels(folder) -> dict | None:
    """What a condition's figure shows, from its `figdata/<condition>` folder; None if it has no method:
    `inputs` ((image, title, kind "image" / "gray" / "disparity") per panel of the first rows, the ground truth
    last, sparse ground truth spread into discs), `methods` ((name, (H, W) disparity, (H, W) |error| px or None,
    error title)), `range` ((lo, hi) px), `frame_id` and `panel` (a panel's (width, height), inches)."""
    folder = pathlib.Path(folder)
    methods = [m for m in METHODS if (folder / f"method_{m}.npy").exists()]
    if not methods:
        return None
    gt = np.load(folder / "gt.npy").astype(np.float32)
    preds = {m: np.load(folder / f"method_{m}.npy").astype(np.float32) for m in methods}
    has_gt = bool(np.isfinite(gt).any())
    panel = panel_size(gt.shape)
    inputs, owners = _inputs(folder), None
    if has_gt:
        label = "ground truth disparity"
        if is_sparse(gt):
            owners = disc_owners(np.isfinite(gt), disc_radius(gt.shape, panel))
            label = f"ground truth: {int(np.isfinite(gt).sum())} points (as discs)"
        inputs.append((gt if owners is None else spread(gt, owners), label, "disparity"))
    rows = []
    for m in methods:
        err = np.abs(preds[m] - gt) if has_gt else None  # NaN where the ground truth is unknown
        title = f"|error| (MAE {float(np.nanmean(err)):.2f} px)" if has_gt else ""
        rows.append((m, preds[m], err if owners is None or err is None else spread(err, owners), title))
    return {"inputs": inputs, "methods": rows, "panel": panel,
            "range": disparity_range(*preds.values(), ground_truth=gt if has_gt else None),
            "frame_id": json.loads((folder / "meta.json").read_text())["frame_id"]}


def disc_radius(image_shape, panel_wh: tuple[float, float]) -> float:
    """A sparse point's disc radius in image pixels: `DISC_DISPLAY_PX` across on the picture, at least 2 px."""
    return max(2.0, DISC_DISPLAY_PX / 2 * image_shape[1] / (panel_wh[0] * DPI))


def condition_figure(folder, path, title: str = "") -> pathlib.Path | None:
    """Draw one condition's figure from a `figdata/<condition>` folder to `path` (module doc); None if it has
    no method."""
    content = figure_panels(folder)
    if content is None:
        return None
    inputs, methods, panel = content["inputs"], content["methods"], content["panel"]
    plt = pyplot()
    lo, hi = content["range"]
    kinds = {"image": {}, "gray": {"cmap": "gray", "vmin": 0, "vmax": 255},
             "disparity": {"cmap": plt.get_cmap("turbo").with_extremes(bad=NO_VALUE), "vmin": lo, "vmax": hi},
             "error": {"cmap": plt.get_cmap("magma").with_extremes(bad=NO_VALUE), "vmin": 0.0,
                       "vmax": ERROR_MAX_PX}}
    per_method = 1 + (methods[0][2] is not None)  # a disparity row, and an error row below it
    cols = grid_columns([len(inputs)] + [len(methods)] * per_method, panel)
    input_rows = math.ceil(len(inputs) / cols)
    rows = input_rows + math.ceil(len(methods) / cols) * per_method
    cells = {divmod(k, cols): cell for k, cell in enumerate(inputs)}
    for k, (name, disparity, error, error_title) in enumerate(methods):
        chunk, col = divmod(k, cols)
        row = input_rows + chunk * per_method
        cells[row, col] = (disparity, name, "disparity")
        if error is not None:
            cells[row + 1, col] = (error, error_title, "error")
    fig = plt.figure(figsize=figure_size(cols, rows, panel), layout="constrained")
    grid = fig.add_gridspec(rows, cols + 1, width_ratios=[panel[0]] * cols + [0.12])
    drawn = {}
    for (row, col), (image, name, kind) in cells.items():
        ax = fig.add_subplot(grid[row, col])
        ax.set_axis_off()
        drawn[row, col] = ax.imshow(image, interpolation="nearest", **kinds[kind])
        ax.set_title(name, fontsize=7)
    fig.colorbar(drawn[input_rows, 0], cax=fig.add_subplot(grid[input_rows, cols]), label="disparity (px)")
    if per_method == 2:
        fig.colorbar(drawn[input_rows + 1, 0], cax=fig.add_subplot(grid[input_rows + 1, cols]),
                     label="|error| (px)")
    fig.suptitle(title or f"{pathlib.Path(folder).name}: frame {content['frame_id']}", fontsize=9)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return pathlib.Path(path)


def metric_bars(results: dict, path) -> pathlib.Path | None:
    """Bar chart of each metric per method and condition from a results.json dict; None if nothing to plot."""
    conditions = list(results)
    methods = [m for m in METHODS if any(m in results[c] for c in conditions)]
    shown = [k for k in BAR_METRICS
             if any(results[c].get(m, {}).get(k) is not None for c in conditions for m in methods)]
    if not methods or not shown:
        return None
    ncols = 2
    nrows = math.ceil(len(shown) / ncols)
    plt = pyplot()
    fig, axes = plt.subplots(nrows, ncols, figsize=(max(8, 0.9 * len(methods)) * ncols / 1.4, 2.6 * nrows),
                             squeeze=False)
    width = 0.8 / len(conditions)
    x = np.arange(len(methods))
    for ax, metric in zip(axes.ravel(), shown):
        for k, c in enumerate(conditions):
            vals = [results[c].get(m, {}).get(metric) for m in methods]
            ax.bar(x + (k - (len(conditions) - 1) / 2) * width, [np.nan if v is None else v for v in vals],
                   width, label=c)
        title, unit, _ = TABLE_METRICS.get(metric, (metric, "", 0))
        ax.set_title(f"{title} ({unit.split(',')[0]})" if unit else title, fontsize=8)
        ax.set_xticks(x, methods, rotation=45, ha="right", fontsize=6)
        ax.tick_params(axis="y", labelsize=6)
    for ax in axes.ravel()[len(shown):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=6, ncol=len(conditions))
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return pathlib.Path(path)


def write_figures(out, results: dict) -> list[pathlib.Path]:
    """All figures of the evaluation in `out` (see module doc); returns the written PNG paths."""
    out = pathlib.Path(out)
    paths = [condition_figure(meta.parent, out / f"figure_{meta.parent.name}.png")
             for meta in sorted((out / FIGDATA).glob("*/meta.json"))]
    return [path for path in paths + [metric_bars(results, out / "metrics.png")] if path]
