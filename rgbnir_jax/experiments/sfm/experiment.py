"""`python -m rgbnir_jax.experiments.sfm [--data DIR] [--quick] [--out DIR]`: structure from motion on RGB, NIR
and fused images under each lighting condition (Kim and Baek 2025, Fig. 7 and the supplement: COLMAP on fused
images at night).

Per condition, COLMAP (`colmap.py`) reconstructs the left views of one sequence from each input
(`inputs.INPUTS`) with the same settings and the sequence's known intrinsics; each reconstruction is a table
row (`metrics.summarize`).  The sequences: the rig rendered along a short arc through one procedural scene per
preset of `contract.CONDITIONS`, or with `--data DIR` the left views of a released-layout folder or capture, one
per condition found there (no true path, so no position error).  Outputs under `--out` (`report.py`):
`<condition>/table.json` and `table.md`, `results.md`, `sparse_clouds.png`, and the COLMAP workspaces
`colmap/<condition>/<input>/`.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np
from tqdm import tqdm

from rgbnir_jax.cli import run_command
from rgbnir_jax.inference import load_image_fusion_model
from rgbnir_jax.contract import CONDITIONS

from rgbnir_jax.experiments.sfm import colmap, inputs, report
from rgbnir_jax.experiments.sfm.metrics import summarize

__all__ = ["build_parser", "run", "main"]

PROG = "python -m rgbnir_jax.experiments.sfm"
DEFAULT_WEIGHTS = "checkpoints/small/image_fusion.npz"  # the small demo HSVNet the README's SfM table was made with
# the defaults and what --quick puts in their place (where not given)
DEFAULTS = dict(views=8, height=240, width=320, conditions=",".join(CONDITIONS), inputs=",".join(inputs.INPUTS))
QUICK = dict(views=5, height=160, width=224, conditions="day,night", inputs="rgb,nir,hsv,learned")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/sfm", help="output folder (default out/sfm)")
    p.add_argument("--data", default=None, help="a released-layout folder or capture instead of the rendered paths")
    p.add_argument("--conditions", default=None, help=f"comma list (default {DEFAULTS['conditions']}; rendered only)")
    p.add_argument("--inputs", default=None, help=f"comma list (default {DEFAULTS['inputs']})")
    p.add_argument("--views", type=int, default=None, help="views per rendered path (default 8)")
    p.add_argument("--height", type=int, default=None, help="rendered image height, px (default 240)")
    p.add_argument("--width", type=int, default=None, help="rendered image width, px (default 320)")
    p.add_argument("--span", type=float, default=20.0, help="the rendered arc's angle, degrees (default 20)")
    p.add_argument("--seed", type=int, default=3, help="procedural scene and lighting seed (default 3)")
    p.add_argument("--max-frames", type=int, default=30, help="--data: frames per condition (default 30)")
    p.add_argument("--stride", type=int, default=1, help="--data: take every n-th frame (default 1)")
    p.add_argument("--weights", default=DEFAULT_WEIGHTS,
                   help=f"HSVNet weights for the learned input (default {DEFAULT_WEIGHTS})")
    p.add_argument("--threads", type=int, default=2, help="COLMAP CPU threads (default 2)")
    p.add_argument("--quick", action="store_true", help="a small run for tests: " + ", ".join(
        f"{k} {v}" for k, v in QUICK.items()))
    p.add_argument("--debug", action="store_true", help="tracebacks for errors")
    return p


def _settings(args) -> dict:
    fill = QUICK if args.quick else DEFAULTS
    out = {k: getattr(args, k) if getattr(args, k) is not None else fill.get(k, DEFAULTS[k]) for k in DEFAULTS}
    for key, known in (("conditions", CONDITIONS), ("inputs", inputs.INPUTS)):
        out[key] = [v for v in out[key].split(",") if v]
        bad = [v for v in out[key] if v not in known]
        if bad:
            raise ValueError(f"--{key} must be among {known}, got {bad}")
    for key in ("views", "height", "width"):
        if out[key] < (3 if key == "views" else 32):
            raise ValueError(f"--{key} is too small: {out[key]}")
    return out


def _sequences(args, settings) -> list:
    """The sequences to reconstruct: the dataset's, or one lazily rendered path per condition (a callable)."""
    if args.data is not None:
        found = inputs.dataset_sequences(args.data, max_frames=args.max_frames, stride=args.stride)
        return [lambda s=s: s for s in found]
    return [lambda c=c: inputs.rendered_sequence(c, views=settings["views"], height=settings["height"],
                                                     width=settings["width"], seed=args.seed, span_deg=args.span)
            for c in settings["conditions"]]


def run(args) -> list[dict]:
    """Run the experiment for parsed `args`; returns the tables (also written under `args.out`)."""
    pycolmap = colmap.import_pycolmap()
    settings = _settings(args)
    out = pathlib.Path(args.out)
    model = None
    if "learned" in settings["inputs"]:
        if not pathlib.Path(args.weights).exists():
            raise ValueError(f"--weights {args.weights} does not exist (or leave 'learned' out of --inputs)")
        # each image fused on its own, and no release crop (it would shift images whose size is not a
        # multiple of 32, which the fixed intrinsics would not follow)
        model = load_image_fusion_model(args.weights, fusion_stats="sample", release_crop=False)
    sequences = _sequences(args, settings)
    bar = tqdm(total=len(sequences) * len(settings["inputs"]), desc="sfm", unit="model", file=sys.stderr)
    tables, clouds, truths = [], {}, {}
    for make_sequence in sequences:
        start = time.perf_counter()
        bar.set_postfix_str("rendering" if args.data is None else "reading")
        sequence = make_sequence()
        condition = sequence["condition"]
        bar.set_postfix_str(f"{condition}: fusing")
        images = inputs.make_inputs(sequence, settings["inputs"], model)
        rows, clouds[condition], truths[condition] = [], {}, {}
        for name, views in images.items():
            bar.set_postfix_str(f"{condition}: {name}")
            sparse = colmap.reconstruct(dict(zip(sequence["names"], views)), sequence["K"],
                                        out / "colmap" / condition / name, threads=args.threads, seed=args.seed)
            rows.append(summarize(name, sparse, len(views), sequence["true_centres"]))
            clouds[condition][name] = sparse
            truth = sequence["true_centres"]
            truths[condition][name] = None if truth is None or not sparse.image_names else \
                np.stack([truth[n] for n in sparse.image_names])
            bar.update()
        table = {"condition": condition, "source": sequence["source"], "setup": sequence["setup"], "rows": rows,
                 "pycolmap": pycolmap.__version__, "seconds": round(time.perf_counter() - start, 1)}
        report.write_table(out, table)
        tables.append(table)
    bar.close()
    report.write_results(out, tables)
    report.plot_clouds(out / "sparse_clouds.png", clouds, truths)
    return tables


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body() -> int:
        tables = run(args)
        print((pathlib.Path(args.out) / "results.md").read_text())
        print(json.dumps({"out": str(args.out), "conditions": [t["condition"] for t in tables]}))
        return 0

    return run_command(PROG, body, debug=args.debug)

