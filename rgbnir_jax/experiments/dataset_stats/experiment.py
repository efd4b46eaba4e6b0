"""`python -m rgbnir_jax.experiments.dataset_stats DIR --out OUT`: the figures of the paper's Fig. 2(c) for any
released-layout folder (the real dataset, a capture, a rendered set, `python -m rgbnir_jax.cli.sample`).

Read from the HDF5 attributes only, per frame group `frame/<id>` of every sequence folder: the `condition`;
exposure and gain per modality from the `image` group (`EXPOSURE_KEYS`, `GAIN_KEYS`, in the order tried: the
capture writer's and the renderer's names; shown in the stored unit); LiDAR returns, the rows of `lidar/points`
that are finite and not all zero; and the frames the reader skips (`frame_filters.frame_error`).  A field a
folder lacks is counted as missing, never an error.  Writes into OUT (one writer): `stats.json`, `summary.md`
and PNG figures (`report.py`).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib

import h5py
import numpy as np
from tqdm import tqdm

from rgbnir_jax.cli import run_command
from rgbnir_jax.contract import CONDITIONS, condition_or_unknown
from rgbnir_jax.data.frame_filters import frame_error
from rgbnir_jax.data.released import attribute_text, find_sequences
from rgbnir_jax.experiments.dataset_stats.report import summary_markdown, write_figures
from rgbnir_jax.files.folder_lock import hold_folder

PROG = "python -m rgbnir_jax.experiments.dataset_stats"
MODALITIES = ("rgb", "nir")
EXPOSURE_KEYS = {m: (f"{m}_exposure_left", f"{m}_exposure") for m in MODALITIES}
GAIN_KEYS = {m: (f"{m}_gain_left", f"{m}_gain") for m in MODALITIES}


def _number(attrs, keys) -> float | None:
    for key in keys:
        if key in attrs:
            try:
                value = float(np.asarray(attrs[key]).reshape(-1)[0])
            except (TypeError, ValueError, IndexError):
                return None
            return value if math.isfinite(value) else None
    return None


def lidar_point_count(points) -> int:
    """Returns of one scan: rows of the (N, 3) `points` that are finite and not all zero."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    return int(np.count_nonzero(np.all(np.isfinite(points), 1) & np.any(points != 0, 1)))


def frame_record(group: h5py.Group) -> dict:
    """One frame group's statistics: condition, exposure / gain per modality (None where absent), LiDAR returns
    (None without `lidar/points`), flagged (the reader's skip reason or None)."""
    attrs = group.attrs
    image = group["image"].attrs if "image" in group else {}
    points = group["lidar/points"] if "lidar/points" in group else None
    return {"condition": condition_or_unknown(attribute_text(attrs.get("condition", ""))),
            "exposure": {m: _number(image, EXPOSURE_KEYS[m]) for m in MODALITIES},
            "gain": {m: _number(image, GAIN_KEYS[m]) for m in MODALITIES},
            "lidar_points": None if points is None else lidar_point_count(points[()]),
            "flagged": frame_error(attrs)}


def collect(root, *, progress: bool = True) -> dict:
    """Per-frame records of every sequence under `root`: {"root", "sequences": {name: [record + frame_id]}}, a
    sequence named by its folder relative to `root` ("." for `root`); FileNotFoundError when it holds no HDF5."""
    root = pathlib.Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"root: {root} is not a folder")
    sequences = find_sequences(root)
    if not sequences:
        raise FileNotFoundError(f"root: {root} holds no *.hdf5 file (not a released-layout folder)")
    out = {}
    for seq in tqdm(sequences, desc="sequences", unit="seq", disable=not progress, dynamic_ncols=True):
        frames = {}
        for h5_path in sorted(seq.glob("*.hdf5")):
            with h5py.File(h5_path, "r") as f:
                for fid in sorted(f["frame"]) if "frame" in f else []:
                    frames[fid] = {"frame_id": fid, **frame_record(f["frame"][fid])}
        out[str(seq.relative_to(root))] = [frames[k] for k in sorted(frames)]
    return {"root": str(root), "sequences": out}


def _histogram(values: list[float], bins: int) -> dict:
    counts, edges = np.histogram(np.asarray(values, np.float64), bins=bins)
    return {"counts": counts.tolist(), "edges": edges.tolist()}


def summarise(collected: dict, *, bins: int = 20) -> dict:
    """The Fig. 2(c) numbers from `collect`'s records, JSON-able: frames, frames_per_condition, frames_per_sequence,
    flagged (reason -> frames), exposure / gain per modality and lidar_points: {frames, missing, min, max, mean,
    histogram (`bins` bins)}, or {frames: 0, missing} where no frame has the field."""
    frames = [r for seq in collected["sequences"].values() for r in seq]
    present = {r["condition"] for r in frames}
    order = [c for c in CONDITIONS if c in present] + sorted(present - set(CONDITIONS))
    flagged: dict[str, int] = {}
    for r in frames:
        if r["flagged"]:
            flagged[r["flagged"]] = flagged.get(r["flagged"], 0) + 1

    def stats(values: list) -> dict:
        have = [v for v in values if v is not None]
        if not have:
            return {"frames": 0, "missing": len(values)}
        return {"frames": len(have), "missing": len(values) - len(have), "min": min(have), "max": max(have),
                "mean": float(np.mean(have)), "histogram": _histogram(have, bins)}

    return {"root": collected["root"], "frames": len(frames),
            "frames_per_condition": {c: sum(r["condition"] == c for r in frames) for c in order},
            "frames_per_sequence": {name: len(seq) for name, seq in collected["sequences"].items()},
            "flagged": flagged,
            "exposure": {m: stats([r["exposure"][m] for r in frames]) for m in MODALITIES},
            "gain": {m: stats([r["gain"][m] for r in frames]) for m in MODALITIES},
            "lidar_points": stats([r["lidar_points"] for r in frames])}


def run(root, out, *, bins: int = 20, progress: bool = True) -> dict:
    """Collect, summarise and write `stats.json`, `summary.md` and the figures into `out`; returns the summary."""
    collected = collect(root, progress=progress)
    summary = summarise(collected, bins=bins)
    out = pathlib.Path(out)
    with hold_folder(out, "dataset_stats"):
        figures = write_figures(out, summary)
        summary["figures"] = [p.name for p in figures]
        (out / "stats.json").write_text(json.dumps({**summary, "per_frame": collected["sequences"]}, indent=1))
        (out / "summary.md").write_text(summary_markdown(summary))
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("root", help="a released-layout folder (sequence folders holding *.hdf5, or one of them)")
    p.add_argument("--out", required=True, help="output folder for stats.json, summary.md and the PNGs")
    p.add_argument("--bins", type=int, default=20, help="histogram bins (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--debug", action="store_true", help="full tracebacks")
    args = p.parse_args(argv)

    def body() -> int:
        if args.bins < 1:
            raise ValueError(f"--bins must be at least 1, got {args.bins}")
        summary = run(args.root, args.out, bins=args.bins, progress=not args.no_progress)
        print((pathlib.Path(args.out) / "summary.md").read_text())
        print(f"wrote {args.out}/stats.json, summary.md and {len(summary['figures'])} figures")
        return 0
    return run_command(PROG, body, debug=args.debug)

