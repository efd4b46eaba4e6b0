"""`python eval.py`: evaluate stereo methods on RGB-NIR frames per lighting condition (see `main`); the command
line over `rgbnir_jax.evaluation`."""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

from rgbnir_jax.cli import run_command
from rgbnir_jax.cli.compile_cache import FLAG_HELP, setup_command_line
from rgbnir_jax.data import FORMATS, open_dataset
from rgbnir_jax.evaluation import checkpoints, figures, paper_tables, report
from rgbnir_jax.evaluation.export import FusedExporter
from rgbnir_jax.evaluation.leftovers import entries, missing_folders, remove_leftovers
from rgbnir_jax.evaluation.methods import LEARNED_FUSION_MODES, METHODS, MethodRunner, select_methods
from rgbnir_jax.evaluation.metrics import DEFAULT_MAX_DEPTH_M, depth_rule
from rgbnir_jax.evaluation.runner import CURRENT, FRAMES_FILE, evaluate, read_records
from rgbnir_jax.evaluation.sequence import DEFAULT_SIZE, ProceduralSequence
from rgbnir_jax.files.folder_lock import hold_folder

DEFAULT_OUT = pathlib.Path("out/eval")


class _FirstFrames:
    """The first `count` frames of a dataset (same item contract)."""

    def __init__(self, dataset, count: int):
        self.dataset, self.count = dataset, min(int(count), len(dataset))
        self.has_nir, self.benchmark = getattr(dataset, "has_nir", True), getattr(dataset, "benchmark", None)

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < self.count:
            raise IndexError(index)
        return self.dataset[index]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="eval.py", description="Evaluate stereo methods on RGB-NIR frames, per lighting condition. "
        "Without --data, a built-in procedural sequence is rendered under day, night, indoor and dark-indoor "
        "lighting. Methods whose weights are not found are skipped (and said so).")
    p.add_argument("--data", help="dataset folder: the released layout, SceneFlow, or an RGB stereo benchmark "
                   "(Middlebury 2014, ETH3D two-view, KITTI 2012/2015; RGB methods only, scored with the "
                   "benchmark's own metric), see data/README.md; default: the built-in procedural sequence")
    p.add_argument("--format", choices=FORMATS, default="auto",
                   help="--data's format (default auto: detected from the folder)")
    p.add_argument("--methods", nargs="*", default=["all"],
                   help="names or patterns (comma or space separated), default all: " + ", ".join(METHODS))
    p.add_argument("--out", default=str(DEFAULT_OUT), help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    p.add_argument("--no-compile-cache", action="store_true", help=FLAG_HELP)
    p.add_argument("--no-demo", action="store_true",
                   help="do not fall back on the committed demo weights (checkpoints/demo/) for missing models")
    p.add_argument("--checkpoints", default=str(checkpoints.DEFAULT_CHECKPOINT_DIR),
                   help="folder searched for weights not given by flag (default checkpoints/)")
    p.add_argument("--raft-stereo", help="RAFT-Stereo weights (raftstereo-*.pth, .npz, .safetensors, orbax dir)")
    p.add_argument("--image-fusion", help="learned image-fusion weights (model_image_fusion.pth, ...)")
    p.add_argument("--feature-fusion", help="feature-fusion stereo weights (model_feature_fusion.pth, ...)")
    p.add_argument("--iters", type=int, default=None, help="RAFT-Stereo iterations (default: the model's)")
    p.add_argument("--feature-fusion-iters", type=int, default=None, help="feature-fusion iterations")
    p.add_argument("--max-disparity", type=int, default=None,
                   help="SGBM search range, a multiple of 16 (default: a benchmark's own ndisp, else a quarter "
                   "of the width)")
    p.add_argument("--max-depth", default=f"{DEFAULT_MAX_DEPTH_M:g}", metavar="M|none",
                   help=f"depth metrics' maximum depth in metres: LiDAR points beyond it are left out, predictions "
                   f"are clipped to it and failed ones (no valid depth) scored at it (default {DEFAULT_MAX_DEPTH_M:g}, "
                   "the KITTI / Eigen et al. cap as monodepth2's evaluate_depth.py uses it, a convention); 'none' "
                   "(or 'inf'): no cap, the paper's rule: every LiDAR point, failed predictions left out of the "
                   "errors and reported apart (count and share)")
    p.add_argument("--learned-fusion", choices=LEARNED_FUSION_MODES, default="pair",
                   help="learned image fusion: 'pair' fuses left and right in one batch, as the release does (its "
                   "batch norms use that batch's statistics; default); 'view' fuses each view alone")
    p.add_argument("--frames-per-condition", type=int, default=4, help="built-in sequence: scenes per lighting")
    p.add_argument("--size", type=int, nargs=2, default=DEFAULT_SIZE, metavar=("H", "W"),
                   help=f"built-in sequence: image size (default {DEFAULT_SIZE[0]} {DEFAULT_SIZE[1]})")
    p.add_argument("--seed", type=int, default=0, help="built-in sequence: seed")
    p.add_argument("--max-frames", type=int, default=None, help="evaluate only the first N frames")
    p.add_argument("--export-fused", metavar="DIR", help="also write the fused images for COLMAP / YOLO tools")
    p.add_argument("--fresh", action="store_true", help="start over: discard the per-frame results an earlier "
                   "run wrote in --out (a rerun with other settings is refused without it)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _open(args):
    if args.data is None:
        seq = ProceduralSequence(args.frames_per_condition, tuple(args.size), args.seed)
        return seq, seq.describe()
    return open_dataset(args.data, format=args.format), f"data {pathlib.Path(args.data).resolve()}"


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_command_line(not args.no_compile_cache)  # before anything compiles (rgbnir_jax/cli/compile_cache.py)
    return run_command("eval.py", lambda: _run(args), debug=args.debug,
                       interrupted=lambda: _interrupted(args.out),
                       memory_hint=lambda: f"on {CURRENT.get('frame', 'the first frame')}; evaluate "
                                           "smaller frames (--size, or a downscaled --data), fewer --iters / "
                                           "--feature-fusion-iters")


def _interrupted(out) -> str:
    """Where an interrupted evaluation stopped and how to go on (the line after `eval.py: interrupted; `)."""
    try:
        frames = len({r["index"] for r in read_records(pathlib.Path(out) / FRAMES_FILE)})
    except Exception:  # noqa: BLE001 -- the records are not readable: say where they are anyway
        frames = None
    if frames == 0:
        return "no frame was evaluated and nothing was saved; run the same command again to start"
    saved = "" if frames is None else f"results of {frames} frame{'s' * (frames != 1)} are "
    return (f"{saved or 'the per-frame results so far are '}saved in {out}; run the same command again to resume "
            "from there (--fresh starts over)")


def _run(args) -> int:
    """Hold `--out`'s one-writer lock (a second eval.py on it exits 2 naming the first), then evaluate; a run
    that fails before its first record leaves `--out` as it found it (`leftovers.py`)."""
    created, before = missing_folders(args.out), entries(args.out)
    with hold_folder(args.out, "eval.py"):
        rc = None
        try:
            rc = _evaluate(args)
        finally:
            if rc != 0:  # an error or an exception; the lock is still held while its file is removed
                remove_leftovers(args.out, before, created)
        return rc


def _evaluate(args) -> int:
    start = time.perf_counter()
    try:
        methods = select_methods(args.methods)
        explicit = {"raft": args.raft_stereo, "image_fusion": args.image_fusion,
                    "feature_fusion": args.feature_fusion}
        found, reasons = checkpoints.resolve_checkpoints(args.checkpoints, explicit, demo=not args.no_demo)
        needed = set().union(*(m.needs for m in methods)) if methods else set()
        # the first method that can run gets its weights now, the others (files `model.save` wrote) are read
        # and checked now and built when their first method runs: the first result comes sooner
        first = next((m.needs for m in methods if not m.unavailable and m.needs <= set(found)), set())
        models = checkpoints.open_models(found, needed, first)
        max_depth_m = parse_max_depth(args.max_depth)
        runner = MethodRunner(models, raft_iters=args.iters, feature_fusion_iters=args.feature_fusion_iters,
                              max_disparity=args.max_disparity, learned_fusion=args.learned_fusion)
        dataset, identity = _open(args)
        if args.max_frames is not None:
            dataset = _FirstFrames(dataset, args.max_frames)
            identity += f", first {len(dataset)} frames"
    except ValueError as err:  # bad flags, missing checkpoint path, unreadable dataset (DataError)
        print(f"eval.py: error: {err}", file=sys.stderr)
        return 2
    no_nir = "" if getattr(dataset, "has_nir", True) else \
        f"{_benchmark_name(dataset)} is an RGB benchmark: its frames have no NIR views"
    runnable = [m for m in methods if not runner.missing(m) and not (no_nir and m.needs_nir)]
    skipped = {m.name: m.unavailable or (no_nir if m.needs_nir else "") or
               "; ".join(reasons.get(n, f"{n} weights not loaded") for n in runner.missing(m))
               for m in methods if m not in runnable}
    print(f"evaluating {identity}: {len(dataset)} frames")
    print(f"running {len(runnable)} methods: {', '.join(m.name for m in runnable) or '-'}")
    by_reason: dict[str, list[str]] = {}
    for name, why in skipped.items():
        by_reason.setdefault(why, []).append(name)
    for why, names in by_reason.items():
        print(f"skipped {', '.join(names)}: {why}")
    used = sorted(set().union(*(m.needs for m in runnable)) & set(found))
    size = _frame_size(dataset) if used and len(dataset) else None
    for line in dict.fromkeys(checkpoints.size_caveat(n, found[n], size) for n in used if size):
        if line:
            print(line)
    if not runnable:
        print("eval.py: error: no method can run (see the reasons above)", file=sys.stderr)
        return 2
    exporter = FusedExporter(args.export_fused, runner) if args.export_fused else None
    try:
        records = evaluate(dataset, runner, runnable, args.out, identity=identity, fresh=args.fresh,
                           progress=not args.no_progress, on_frame=exporter,
                           max_depth_m=math.inf if max_depth_m is None else max_depth_m,
                           settings={"max_depth_m": max_depth_m})  # None in run.json: no cap
    except ValueError as err:
        print(f"eval.py: error: {err}", file=sys.stderr)
        return 2
    names = {m.name for m in runnable}
    records = [r for r in records if r.get("method") in names or r["kind"] == "bad_frame"]
    results = report.aggregate(records)
    counts = report.count_problems(records, len(dataset), skipped)
    labels = {n: checkpoints.weights_label(found.get(n)) for n in set().union(*(m.needs for m in runnable))}
    sources = {m.name: runner.source(m) + "".join(dict.fromkeys(labels[n] for n in sorted(m.needs)))
               for m in runnable}
    paper = report.paper_comparison(dataset)
    paths = report.write_report(args.out, results, counts, title=identity, sources=sources,
                                max_depth_m=max_depth_m, paper=paper)
    if counts["frames_scored"] == 0:  # nothing to report: an error, not a table of "-"
        first = " ".join((counts["unreadable"] + counts["errors"] + ["no frame had ground truth to score"])[0].split())
        print(f"eval.py: error: no frame was scored ({counts['frames']} frames, {counts['unreadable_frames']} "
              f"unreadable, {counts['method_errors']} method errors; first: {first})", file=sys.stderr)
        return 1
    pngs = [] if args.no_figures else figures.write_figures(args.out, results)
    _summary(results, counts, paths + pngs, exporter, time.perf_counter() - start, max_depth_m, paper[0])
    return 0


SUMMARY_METRICS = ("disp_mae", "disp_bad1", "disp_bad3", "depth_mae", "depth_rmse", "delta1")


def _print_table(header, rows) -> None:
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    for r in [header] + rows:
        print("  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))


def _frame_size(dataset) -> tuple[int, int]:
    """(H, W) of the dataset's frames: the built-in sequence's size, else the first frame's."""
    size = getattr(dataset, "size", None)
    if size is None and hasattr(dataset, "dataset"):
        size = getattr(dataset.dataset, "size", None)
    if size is None:
        size = dataset[0]["rgb_left"].shape[:2]
    return int(size[0]), int(size[1])


def _benchmark_name(dataset) -> str:
    names = {"middlebury": "Middlebury 2014", "eth3d": "ETH3D", "kitti2015": "KITTI 2015", "kitti2012": "KITTI 2012"}
    return names.get(getattr(dataset, "benchmark", None) or "", "this Middlebury / ETH3D folder")


def parse_max_depth(text) -> float | None:
    """`--max-depth`'s value: metres (a positive number), or None for 'none' / 'inf' (no cap); ValueError
    naming `--max-depth` otherwise."""
    word = str(text).strip().lower()
    if word in ("none", "inf", "infinity", "off"):
        return None
    try:
        value = float(word)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"--max-depth must be a positive number of metres or 'none' (no cap), got {text!r}")
    return value


def _summary(results, counts, paths, exporter, seconds: float, max_depth_m=DEFAULT_MAX_DEPTH_M,
             paper: bool = False) -> None:
    overall = results.get("all", {}).values()
    if any(v.get("bench_epe") is not None for v in overall):  # an RGB benchmark: its own metrics
        rules = sorted({v["bench_rule"] for v in overall if v.get("bench_rule")})
        shown = [("bench_epe", ""), ("bench_bad", "; ".join(rules))]
    else:
        lead = "disp_mae" if any(v.get("disp_mae") is not None for v in overall) else "depth_rmse"
        shown = [(lead, "")]
    if any(v.get("depth_points") for v in overall):
        print(f"\ndepth rule: {depth_rule(max_depth_m)}")
    for metric, note in shown:
        header, rows = report.table_rows(results, metric, with_source=False)
        title, unit, _ = report.TABLE_METRICS[metric]
        print(f"\n{title} ({note or unit}):")
        _print_table(header, rows)
    if "bench_epe" not in dict(shown):
        header, rows = report.summary_rows(results.get("all", {}), SUMMARY_METRICS)
        if rows:
            print("\nall conditions together (EPE px, bad-1 / bad-3 shares, depth m, delta share):")
            _print_table(header, rows)
    fails = {m: v for m, v in results.get("all", {}).items() if v.get("depth_fail")}
    if fails:
        what = "left out of the errors" if max_depth_m is None else "scored at the maximum depth"
        print(f"depth failures (LiDAR points with no valid predicted depth, {what}): "
              + ", ".join(f"{m} {v['depth_failures']} of {v['depth_points']} ({v['depth_fail']:.3f})"
                          for m, v in fails.items()))
    if paper:
        print(paper_tables.summary_text(results))
    print(f"frames: {counts['frames']} ({counts['frames_scored']} scored, {counts['unreadable_frames']} unreadable, "
          f"{counts['frames_without_lidar']} without LiDAR points, {counts['frames_without_dense_gt']} without "
          f"dense ground truth); method errors: {counts['method_errors']}")
    for e in counts["unreadable"][:5] + counts["errors"][:5]:
        print(f"  {e}")
    if exporter is not None:
        print(f"fused images: {exporter.root} ({exporter.written} images written this run, "
              f"{len(exporter.fusions)} fusions)")
    print("wrote " + ", ".join(str(p) for p in paths))
    print(f"done in {seconds:.1f} s")
