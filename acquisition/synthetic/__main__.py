"""`python -m acquisition.synthetic render --sceneflow DIR --out DIR [--lighting PRESET] [--seed N]`

Renders every SceneFlow frame found under DIR into the released dataset's layout (one sequence folder per
SceneFlow scene under OUT, a `storage.hdf5` beside its frame folders), so that
`rgbnir_jax.data.open_dataset(OUT)` reads it like the real data.  Frame i of the run is rendered with
`fold_in(key(seed), i)`; `--lighting random` draws one of day/night/indoor/dark-indoor per frame.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import jax
import numpy as np
from tqdm import tqdm

from rgbnir_jax.data import layout
from rgbnir_jax.data.errors import DataError, ErrorPolicy
from rgbnir_jax.data.sceneflow import CONDITIONS, find_sceneflow_scenes, load_sceneflow_frame, sceneflow_frames

from .lighting import PRESETS
from .render import render_stereo


def render_sceneflow(sceneflow: str, out: str, *, lighting: str = "random", seed: int = 0,
                     on_error: str = "raise", progress: bool = True) -> dict:
    """Render all frames under `sceneflow` into `out`; returns {"frames": n, "skipped": m}."""
    if lighting != "random" and lighting not in PRESETS:
        raise ValueError(f"lighting must be 'random' or one of {PRESETS}, got {lighting!r}")
    scenes = find_sceneflow_scenes(sceneflow)
    if not scenes:
        raise DataError(f"{sceneflow}: no SceneFlow scene folders (RGB_cleanpass/left) found")
    jobs = [(scene, frame) for scene in scenes for frame in sceneflow_frames(scene)]
    policy = ErrorPolicy(on_error)
    root_key = jax.random.key(seed)
    written = 0
    handles = {}
    try:
        for i, (scene_dir, frame) in enumerate(tqdm(jobs, desc="render", unit="frame", disable=not progress)):
            try:
                scene = load_sceneflow_frame(scene_dir, frame)
            except DataError as e:
                policy.handle(e)
                continue
            key = jax.random.fold_in(root_key, i)
            preset = lighting
            if preset == "random":
                preset = CONDITIONS[int(jax.random.randint(jax.random.fold_in(key, 1), (), 0, len(CONDITIONS)))]
            result = render_stereo(key, scene, preset)
            rel = scene_dir.relative_to(sceneflow) if scene_dir != pathlib.Path(sceneflow) else pathlib.Path(
                scene_dir.name)
            seq = pathlib.Path(out) / rel
            if seq not in handles:
                handles[seq] = layout.open_sequence_h5(seq)
                h, w = scene["disparity_left"].shape
                layout.write_calibration(handles[seq], layout.calibration_from_K(scene["K"], scene["baseline"],
                                                                                 (h, w)))
            attrs = {"condition": preset if preset in CONDITIONS else "unknown", "source": "sceneflow",
                     "sceneflow_frame": str(scene_dir / frame), "lighting_preset": preset,
                     "lighting_json": json.dumps({k: np.asarray(v).tolist() for k, v in result["lighting"].items()})}
            exposures = {"rgb_exposure_left": result["exposure_rgb"], "rgb_exposure_right": result["exposure_rgb"],
                         "nir_exposure_left": result["exposure_nir"], "nir_exposure_right": result["exposure_nir"],
                         "rgb_gain": result["gain_rgb"], "nir_gain": result["gain_nir"]}
            layout.write_frame(seq, handles[seq], frame, result, disparity_gt=scene["disparity_left"],
                               exposures=exposures, attrs=attrs)
            written += 1
    finally:
        for handle in handles.values():
            handle.close()
    return {"frames": written, "skipped": policy.skipped}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m acquisition.synthetic", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    render = sub.add_parser("render", help="render SceneFlow frames to RGB-NIR in the released layout")
    render.add_argument("--sceneflow", required=True, help="a SceneFlow scene folder or a folder above several")
    render.add_argument("--out", required=True, help="output folder")
    render.add_argument("--lighting", default="random", help=f"random or one of {', '.join(PRESETS)}")
    render.add_argument("--seed", type=int, default=0)
    render.add_argument("--on-error", default="raise", choices=("raise", "skip"))
    args = parser.parse_args(argv)
    stats = render_sceneflow(args.sceneflow, args.out, lighting=args.lighting, seed=args.seed,
                             on_error=args.on_error)
    print(f"wrote {stats['frames']} frames to {args.out} ({stats['skipped']} skipped)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
