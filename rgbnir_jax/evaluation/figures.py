"""Pictures of an evaluation (matplotlib, Agg backend, PNG under `out/`).

- `figure_<condition>.png`: the condition's figure frame (runner's `figdata/`): top row the left RGB, NIR,
  each fused input and the ground-truth disparity; then one row with every method's disparity (one colour
  map, `turbo`, one range per figure: the ground truth's 1st..99th percentile) and one row with its absolute
  error against the ground truth (`magma`, 0..5 px; black where there is no ground truth).
- `metrics.png`: a bar chart per metric, bars grouped by method, one colour per condition (and `all`).
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from .methods import INPUT_LABELS, METHODS
from .report import TABLE_METRICS
from .runner import FIGDATA

ERROR_MAX_PX = 5.0
BAR_METRICS = ("bench_epe", "bench_bad", "depth_rmse", "depth_mae", "delta1", "depth_fail", "disp_mae", "disp_rmse", "disp_lt1", "disp_lt3",
               "disp_lt5")


def _pyplot():
    """matplotlib's pyplot on the Agg backend, imported when the first figure is drawn (a slow import that
    `eval.py` need not pay before its first frame)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _show(ax, image, title, **kwargs):
    ax.imshow(image, **kwargs)
    ax.set_title(title, fontsize=7)
    ax.axis("off")


def condition_figure(folder, path, title: str = "") -> pathlib.Path | None:
    """Draw one condition's figure from a `figdata/<condition>` folder to `path`; None if it has no method."""
    folder = pathlib.Path(folder)
    methods = [m for m in METHODS if (folder / f"method_{m}.npy").exists()]
    if not methods:
        return None
    meta = json.loads((folder / "meta.json").read_text())
    rgb, gt = (np.load(folder / f"{n}.npy") for n in ("rgb", "gt"))
    fused = [i for i in INPUT_LABELS if (folder / f"input_{i}.npy").exists()]
    inputs = [(rgb, "RGB (left)", {})]
    if (folder / "nir.npy").exists():  # the RGB benchmarks have no NIR
        nir = np.load(folder / "nir.npy")
        inputs.append((nir[..., 0] if nir.ndim == 3 else nir, "NIR (left)", {"cmap": "gray"}))
    inputs += [(np.clip(np.load(folder / f"input_{i}.npy"), 0, 255).astype(np.uint8), INPUT_LABELS[i], {})
               for i in fused]
    finite = gt[np.isfinite(gt)]
    lo, hi = (np.percentile(finite, [1, 99]) if finite.size else (0.0, 1.0))
    disp_kw = {"cmap": "turbo", "vmin": float(lo), "vmax": float(max(hi, lo + 1e-3))}
    inputs.append((gt, "ground truth disparity", disp_kw))
    cols = max(len(inputs), len(methods))
    plt = _pyplot()
    fig, axes = plt.subplots(3, cols, figsize=(1.9 * cols + 1.0, 5.2), squeeze=False, layout="constrained")
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (image, name, kw) in zip(axes[0], inputs):
        _show(ax, image, name, **kw)
    err_kw = {"cmap": "magma", "vmin": 0.0, "vmax": ERROR_MAX_PX}
    for j, m in enumerate(methods):
        pred = np.load(folder / f"method_{m}.npy")
        im = axes[1, j].imshow(pred, **disp_kw)
        axes[1, j].set_title(m, fontsize=7)
        err = np.where(np.isfinite(gt), np.abs(pred - gt), np.nan)
        mae = np.nanmean(err) if np.isfinite(err).any() else math.nan
        eim = axes[2, j].imshow(np.nan_to_num(err, nan=0.0), **err_kw)
        axes[2, j].set_title(f"|error| (MAE {mae:.2f} px)", fontsize=7)
    fig.colorbar(im, ax=axes[1, :].tolist(), shrink=0.8, label="disparity (px)")
    fig.colorbar(eim, ax=axes[2, :].tolist(), shrink=0.8, label="|error| (px)")
    fig.suptitle(title or f"{folder.name}: frame {meta['frame_id']}", fontsize=9)
    fig.savefig(path, dpi=110)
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
    plt = _pyplot()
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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return pathlib.Path(path)


def write_figures(out, results: dict) -> list[pathlib.Path]:
    """All figures of the evaluation in `out` (see module doc); returns the written PNG paths."""
    out = pathlib.Path(out)
    written = []
    root = out / FIGDATA
    for folder in sorted(root.iterdir()) if root.is_dir() else []:
        if (folder / "meta.json").exists():
            path = condition_figure(folder, out / f"figure_{folder.name}.png")
            if path:
                written.append(path)
    bars = metric_bars(results, out / "metrics.png")
    return written + ([bars] if bars else [])
