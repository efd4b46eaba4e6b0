"""`rgbnir-stereo` (also `python -m rgbnir_jax.predict`): disparity maps for your own stereo images.

  rgbnir-stereo --left 'left/*.png' --right 'right/*.png' --out out/disp                 # RAFT-Stereo on RGB
  rgbnir-stereo --method feature-fusion --left L.png --right R.png --nir-left NL.png --nir-right NR.png
  rgbnir-stereo --sequence data/sample --method image-fusion --out out/fused              # a dataset folder
  rgbnir-stereo --left left.mp4 --right right.mp4 --method sgbm --out out/sgbm            # two videos

Per input pair it writes `<out>/<name>.npy` (float32 (H, W) disparity, pixels, raw: negative where matching
failed), `.pfm`, `_disp16.png` (uint16 = disparity x 256, 0 invalid: KITTI's convention, so negatives become
0; it says how many zeros it wrote), `_colour.png`, and with a calibration (dataset folders) a `.ply` point
cloud.  <name> is the input's path relative to the inputs' common folder (subfolders mirrored: `--left
'g/*/left.png'` writes `<out>/a/left.npy`, ...; a dataset frame `<sequence>/<frame>`); two inputs with one
name are an error before any work.  `--out` defaults to `out/predict` (relative to the current folder).  One
rgbnir-stereo writes into an --out at a time; the same command again (after Ctrl-C, say) skips the pairs
whose outputs are complete and whose inputs did not change, and a run with other settings (--method,
--model, --iters, ...) into that --out is refused: give it another --out.  `--model` defaults to the demo
weights in `checkpoints/demo/` (small models trained on the project's synthetic renders, not the paper's
weights; it warns so).  A pair whose views look swapped (a quick matcher finds its content at negative
disparities) is warned about.  Quote a glob ('left/*.png'): a shell-expanded one is refused with that advice.
"""

from __future__ import annotations

import argparse
import itertools
import pathlib
import sys
from typing import Callable, NamedTuple

import numpy as np
from tqdm import tqdm

from rgbnir_jax.checkpoint import CheckpointMismatchError, checkpoint_kind, describe_checkpoint, read_state_dict
from rgbnir_jax.cli import run_command, stopped_how
from rgbnir_jax.cli.compile_cache import FLAG_HELP, setup_command_line
from rgbnir_jax.evaluation.checkpoints import is_demo, size_caveat
from rgbnir_jax.evaluation.methods import default_max_disparity, sgbm_disparity
from rgbnir_jax.files.folder_lock import hold_folder
from rgbnir_jax.inference import DEMO_WEIGHTS, load_feature_fusion_model, load_image_fusion_model, load_stereo_model
from rgbnir_jax.predict.checks import demo_weights_warning, swapped_views_warning
from rgbnir_jax.predict.inputs import count, dataset_pairs, file_pairs
from rgbnir_jax.predict.outputs import write_outputs
from rgbnir_jax.predict.resume import RunRecord, run_settings

METHODS = ("raft", "feature-fusion", "image-fusion", "sgbm")
KINDS = {"raft": "raft_stereo", "feature-fusion": "feature_fusion", "image-fusion": "image_fusion"}
NIR_METHODS = ("feature-fusion", "image-fusion")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rgbnir-stereo", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n", 2)[2])
    p.add_argument("--left", help="left RGB image, glob ('left/*.png') or video")
    p.add_argument("--right", help="right RGB image, glob or video (matched to --left in sorted order)")
    p.add_argument("--nir-left", help="left NIR image(s) (feature-fusion, image-fusion)")
    p.add_argument("--nir-right", help="right NIR image(s)")
    p.add_argument("--sequence", help="a dataset folder instead (released layout, Middlebury, ETH3D, KITTI)")
    p.add_argument("--method", default="raft", choices=METHODS)
    p.add_argument("--model", help="stereo weights (.pth/.npz/.safetensors/orbax dir; default: demo weights)")
    p.add_argument("--fusion-model", help="image-fusion: HSVNet weights (default: demo weights)")
    p.add_argument("--iters", type=int, default=None, help="refinement iterations (default: the model's)")
    p.add_argument("--dtype", default="float32", choices=("float32", "bfloat16"))
    p.add_argument("--out", default="out/predict", help="output folder (default: out/predict)")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--no-compile-cache", action="store_true", help=FLAG_HELP)
    return p


def _weights(given: str | None, method: str, flag: str) -> str:
    if given:
        if not pathlib.Path(given).exists():
            raise ValueError(f"{flag}: no such checkpoint: {given}")
        return given
    demo = DEMO_WEIGHTS[KINDS[method]]
    if not demo.exists():
        raise ValueError(f"{flag}: not given and no demo weights at {demo}; pass {flag} (see README: weights)")
    return str(demo)


# per model kind (`rgbnir_jax.checkpoint.checkpoint_kind`): the (--method, flag) pairs that take its weights,
# and the advice naming them
_WEIGHTS_FOR = {
    "feature_fusion": ({("feature-fusion", "--model")},
                       "--method feature-fusion --model (with --nir-left/--nir-right)"),
    "image_fusion": ({("image-fusion", "--fusion-model")},
                     "--method image-fusion --fusion-model (with --nir-left/--nir-right)"),
    "raft_stereo": ({("raft", "--model"), ("image-fusion", "--model")},
                    "--method raft --model (or --method image-fusion --model)")}


def _load(loader, path: str, flag: str, method: str, **options):
    """`loader(path, **options)`; weights of another of the project's models say which method and flag take
    them (weights of the right kind that do not fit keep the mismatch's own message)."""
    try:
        return loader(path, **options)
    except CheckpointMismatchError as error:
        try:
            state = read_state_dict(path)
        except Exception:  # noqa: BLE001 -- the original error says it all
            raise error from None
        takers, use = _WEIGHTS_FOR.get(checkpoint_kind(state), (set(), ""))
        if not takers or (method, flag) in takers:
            raise
        as_flag = f" as {flag}" if method in {m for m, _ in takers} else ""
        raise ValueError(f"{flag}: {path} holds the weights of {describe_checkpoint(state).split(' (')[0]}, which "
                         f"--method {method} does not take{as_flag}: use {use}") from error


class Predictor(NamedTuple):
    """The chosen method: `fn(pair) -> (H, W) disparity` (px), its `resume.run_settings`, the weights {flag: path}."""

    fn: Callable
    settings: dict
    weights: dict[str, str]


def make_predictor(args) -> Predictor:
    """The chosen method with its models loaded once; demo weights are said on stderr once they loaded."""
    if args.method == "sgbm":
        return Predictor(lambda pair: sgbm_disparity(pair.rgb_left, pair.rgb_right,
                                                     default_max_disparity(pair.rgb_left.shape[1]))[0],
                         run_settings(args.method, {}, None), {})
    if args.method == "feature-fusion":
        weights = {"--model": _weights(args.model, "feature-fusion", "--model")}
        model = _load(load_feature_fusion_model, weights["--model"], "--model", args.method, compute_dtype=args.dtype)
        models = {"feature_fusion": model}
        fn = lambda p: model.disparity(p.rgb_left, p.rgb_right, p.nir_left, p.nir_right, args.iters)[0]  # noqa: E731
    else:
        weights = {"--model": _weights(args.model, "raft", "--model")}
        if args.method == "image-fusion":
            weights["--fusion-model"] = _weights(args.fusion_model, "image-fusion", "--fusion-model")
        stereo = _load(load_stereo_model, weights["--model"], "--model", args.method, compute_dtype=args.dtype)
        models = {"raft": stereo}
        fn = lambda p: stereo.disparity(p.rgb_left, p.rgb_right, args.iters)[0]  # noqa: E731
        if args.method == "image-fusion":
            models["image_fusion"] = fusion = _load(load_image_fusion_model, weights["--fusion-model"],
                                                     "--fusion-model", args.method, compute_dtype=args.dtype,
                                                     release_crop=False)

            def fn(pair):
                fused = fusion.fuse(np.stack([pair.rgb_left, pair.rgb_right]), np.stack([pair.nir_left, pair.nir_right]))
                return stereo.disparity(fused[:1], fused[1:], args.iters)[0]
    _warn(demo_weights_warning(args.method, weights))
    return Predictor(fn, run_settings(args.method, models, args.iters), weights)


def _n(count: int, word: str) -> str:
    """'1 pair', '2 pairs' ('map' -> 'maps', 'pixel' -> 'pixels')."""
    return f"{count} {word}{'' if count == 1 else 's'}"


def _warn(line: str) -> None:
    """`rgbnir-stereo: <line>` on stderr, above the progress bar (nothing for an empty line)."""
    if line:
        tqdm.write(f"rgbnir-stereo: {line}", file=sys.stderr)


def _loss_summary(totals: dict[str, int], maps: int) -> str:
    """What the lossy outputs left out, summed over the maps written (empty when nothing was)."""
    parts = []
    if totals["png16_zeros"]:
        parts.append(f"{_n(totals['png16_zeros'], 'pixel')} written as 0 (invalid) in _disp16.png (negative, "
                     "non-finite, or at most 1/512 px, which rounds to 0)")
    if totals["png16_saturated"]:
        parts.append(f"{_n(totals['png16_saturated'], 'pixel')} beyond 255.998 px saturated at 65535 in _disp16.png")
    if totals["ply_dropped"]:
        parts.append(f"{_n(totals['ply_dropped'], 'pixel')} without a valid depth left out of the .ply point clouds")
    if not parts:
        return ""
    negative = f"; the .npy / .pfm keep the raw values ({totals['negative']} negative)" if totals["negative"] else ""
    return f"over the {_n(maps, 'map')} written: " + ", ".join(parts) + negative


def run(args) -> int:
    if bool(args.sequence) == bool(args.left or args.right):
        raise ValueError("give either --left and --right (files, globs or videos) or --sequence DIR")
    if not args.sequence and not (args.left and args.right):
        raise ValueError("--left and --right go together")
    if args.iters is not None and args.iters < 1:
        raise ValueError(f"--iters must be >= 1, got {args.iters}")
    total = count(args)  # checks the inputs exist before any model is loaded
    entries = dataset_pairs(args.sequence) if args.sequence else file_pairs(args.left, args.right, args.nir_left,
                                                                            args.nir_right)
    first = next(entries, None)  # also checks that no two inputs share an output name
    with hold_folder(args.out, "rgbnir-stereo"):
        return _predict(args, first, entries, total)


def _predict(args, first, entries, total) -> int:
    if first is None:
        raise ValueError("the inputs hold no stereo pair")
    if args.method in NIR_METHODS and first.pair().nir_left is None:
        raise ValueError(f"the {args.method} method needs NIR images: give --nir-left and --nir-right, or a "
                         "--sequence with NIR")
    predictor, out = make_predictor(args), pathlib.Path(args.out)
    size = first.pair().rgb_left.shape[:2]
    for flag, path in predictor.weights.items():
        if not is_demo(path):  # the demo weights' warning says their size
            _warn(size_caveat(flag, path, size).replace("caveat: ", "warning: ", 1))
    left_view = "the dataset's left image" if args.sequence else "--left"
    written, reused = 0, 0
    totals = {"negative": 0, "png16_zeros": 0, "png16_saturated": 0, "ply_dropped": 0}
    try:
        with RunRecord(out, predictor.settings) as record:
            # no bar when stderr is not a terminal (disable=None), and none left behind by an error (leave=False)
            bar = tqdm(itertools.chain([first], entries), total=total, desc=args.method, unit="pair", disable=None,
                       leave=False)
            for index, entry in enumerate(bar):
                if record.complete(entry.stem, entry.inputs):
                    reused += 1
                    continue
                pair = entry.pair()
                if args.method in NIR_METHODS and pair.nir_left is None:
                    raise ValueError(f"{pair.stem}: the {args.method} method needs NIR images (--nir-left/--nir-right)")
                record.claim(index, entry.stem)
                views = [(pair.rgb_left, pair.rgb_right)] + ([(pair.nir_left, pair.nir_right)] if
                                                             pair.nir_left is not None else [])
                _warn(swapped_views_warning(pair.stem, views, left_view))
                _CURRENT["pair"] = f"the {pair.rgb_left.shape[0]} x {pair.rgb_left.shape[1]} pair {pair.stem}"
                paths, counts = write_outputs(out, pair.stem, np.asarray(predictor.fn(pair)), pair.rgb_left,
                                              pair.calibration)
                record.finish(index, entry.stem, entry.inputs, paths)
                for key, value in counts.items():
                    totals[key] += value
                written += 1
    except KeyboardInterrupt as stop:  # Ctrl-C, or SIGTERM (cli.Terminated)
        kept = f" ({reused} complete from an earlier run kept)" if reused else ""
        print(f"rgbnir-stereo: {stopped_how(stop)} after {_n(written, 'new pair')}{kept}; their outputs are in {out}; "
              "the same command resumes, skipping the pairs already written", file=sys.stderr)
        return 130
    again = f"; reused {_n(reused, 'complete pair')} an earlier run wrote with these settings" if reused else ""
    print(f"wrote {_n(written, 'disparity map')} to {out}{again}")
    summary = _loss_summary(totals, written)
    if summary:
        print(summary)
    return 0


_CURRENT: dict[str, str] = {}  # the pair being computed, for the out-of-memory message


def _memory_hint() -> str:
    where = _CURRENT.get("pair", "the first pair")
    return f"on {where}; downscale the inputs, lower --iters, or use --dtype bfloat16"


IMAGE_FLAGS = ("--left", "--right", "--nir-left", "--nir-right")


def unquoted_glob(argv: list[str]) -> str | None:
    """The one-line error for an image flag followed by several files (a glob the shell expanded), or None."""
    for i, arg in enumerate(argv):
        flag, _, value = arg.partition("=")
        if flag not in IMAGE_FLAGS:
            continue
        values = ([value] if value else []) + list(itertools.takewhile(lambda t: not t.startswith("-"), argv[i + 1:]))
        if len(values) > 1:
            folders = {str(pathlib.Path(v).parent) for v in values}
            suffixes = {pathlib.Path(v).suffix for v in values}
            pattern = (f"{folders.pop()}/*{suffixes.pop() if len(suffixes) == 1 else ''}" if len(folders) == 1
                       else "DIR/*.png")
            return (f"{flag} got {len(values)} files ({values[0]}, {values[1]}{', ...' if len(values) > 2 else ''}):"
                    f" the shell expanded an unquoted glob; quote the pattern so rgbnir-stereo expands it: "
                    f"{flag} '{pattern}'")
    return None


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    glob_error = unquoted_glob(argv)
    if glob_error:
        print(f"rgbnir-stereo: error: {glob_error}", file=sys.stderr)
        return 2
    args = build_parser().parse_args(argv)
    _CURRENT.clear()
    setup_command_line(not args.no_compile_cache)  # before anything compiles (rgbnir_jax/cli/compile_cache.py)
    return run_command("rgbnir-stereo", lambda: run(args), debug=args.debug, memory_hint=_memory_hint)


if __name__ == "__main__":
    sys.exit(main())
