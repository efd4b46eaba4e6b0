"""The summary and figures of `dataset_stats`: markdown and PNGs, each figure only when it has data: frames per
condition and per sequence, exposure and gain histograms per modality, LiDAR returns per frame.
"""

from __future__ import annotations

import pathlib

from rgbnir_jax.evaluation.figures import pyplot

# units as the capture writer and the renderer store them (the release's files name none)
UNITS = {"exposure": "as stored: us in captures, relative in renders",
         "gain": "as stored: dB in captures, linear in renders"}


def _bars(path: pathlib.Path, counts: dict, title: str, xlabel: str) -> pathlib.Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(4.0, 0.5 * len(counts) + 2), 3))
    ax.bar(range(len(counts)), list(counts.values()), color="#4878a8")
    ax.set_xticks(range(len(counts)), list(counts), rotation=45 if len(counts) > 4 else 0, ha="right"
                  if len(counts) > 4 else "center", fontsize=7)
    ax.set_ylabel("frames")
    ax.set_xlabel(xlabel)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _histograms(path: pathlib.Path, per_modality: dict, title: str, xlabel: str) -> pathlib.Path:
    plt = pyplot()
    shown = {m: s for m, s in per_modality.items() if s["frames"]}
    fig, axes = plt.subplots(1, len(shown), figsize=(3.5 * len(shown), 3), squeeze=False)
    for ax, (modality, s) in zip(axes[0], shown.items()):
        edges, counts = s["histogram"]["edges"], s["histogram"]["counts"]
        ax.stairs(counts, edges, fill=True, color="#a85848" if modality == "nir" else "#4878a8")
        ax.set_title(f"{title}: {modality.upper()}", fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel("frames")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_figures(out, summary: dict) -> list[pathlib.Path]:
    """Write the PNGs of `summary` (`dataset_stats.summarise`) into `out`; returns their paths."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [_bars(out / "conditions.png", summary["frames_per_condition"], "frames per lighting condition",
                   "condition"),
             _bars(out / "sequences.png", summary["frames_per_sequence"], "frames per sequence", "sequence")]
    for field in ("exposure", "gain"):
        if any(s["frames"] for s in summary[field].values()):
            paths.append(_histograms(out / f"{field}.png", summary[field], field, f"{field} ({UNITS[field]})"))
    lidar = summary["lidar_points"]
    if lidar["frames"]:
        paths.append(_histograms(out / "lidar_points.png", {"lidar": lidar}, "returns per frame", "points"))
    return paths


def _range(s: dict) -> str:
    return f"{s['min']:.4g} .. {s['max']:.4g} (mean {s['mean']:.4g})"


def summary_markdown(summary: dict) -> str:
    """The summary as markdown: totals, frames per condition and sequence, each field's range or its absence."""
    n = summary["frames"]
    lines = [f"# Dataset statistics: {summary['root']}", "",
             f"{n} frames in {len(summary['frames_per_sequence'])} sequence(s).", "",
             "| condition | frames |", "|---|---|"]
    lines += [f"| {c} | {k} |" for c, k in summary["frames_per_condition"].items()]
    lines += ["", "| sequence | frames |", "|---|---|"]
    lines += [f"| {s} | {k} |" for s, k in summary["frames_per_sequence"].items()]
    lines += ["", "| field | frames with it | range |", "|---|---|---|"]
    for field in ("exposure", "gain"):
        for modality, s in summary[field].items():
            lines.append(f"| {modality.upper()} {field} | {s['frames']} of {n} | "
                         f"{_range(s) if s['frames'] else 'not recorded in this folder'} |")
    lidar = summary["lidar_points"]
    lines.append(f"| LiDAR points per frame | {lidar['frames']} of {n} | "
                 f"{_range(lidar) if lidar['frames'] else 'no lidar/points in this folder'} |")
    lines.append("")
    missing = [f"{m.upper()} {field}" for field in ("exposure", "gain") for m, s in summary[field].items()
               if s["missing"]]
    if not lidar["frames"] or lidar["missing"]:
        missing.append("LiDAR points")
    if missing:
        lines += [f"Missing in some or all frames: {', '.join(missing)} (counted as missing, not read as 0).", ""]
    lines += [f"Units: exposure {UNITS['exposure']}; gain {UNITS['gain']}.", ""]
    if summary["flagged"]:
        lines += ["Frames the reader skips (align_error / exposure_error flags): " +
                  ", ".join(f"{k} {v}" for k, v in summary["flagged"].items()), ""]
    if summary.get("figures"):
        lines += ["Figures: " + ", ".join(summary["figures"]), ""]
    return "\n".join(lines)
