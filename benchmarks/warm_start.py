"""The warm start on a rendered sequence with camera motion: iterations it needs, and the frames per second.

    python -m benchmarks.warm_start [--checkpoint SRC] [--config-file configs/tiny.py] [--frames 8]
        [--size 96 128] [--shift 2] [--json PATH]

The sequence: one procedural scene (`acquisition.synthetic.procedural_scene`) rendered under day lighting
(`render_stereo`) `shift * (frames - 1)` pixels wider than a frame; frame t is the window starting at column
`t * shift`, so the camera pans `shift` px right per frame and the ground truth moves with it.  Frame 0 is a
cold start with `max_iters` iterations; every later frame starts from the previous frame's output (not
warped to the new view, as a sequence would run it) with k iterations.  For each k the chain is run anew and
its mean end-point error over frames 1.. is compared with the cold start's at `max_iters` on the same frames:
the answer is the smallest k that reaches it (and the smallest k that reaches the cold start's best EPE
over its iterations, which differs for weights whose error grows again).  Frames per second are the jitted `disparity` at k and at
`max_iters` iterations and at every k (median of 15 calls after a warm-up).

`--checkpoint` takes any `load_stereo_model` source (its architecture guessed as the loader does) or a
training workdir (`train.py --workdir`: its latest orbax checkpoint; give its `--config-file`, a training
config whose `model` section is the architecture).  Without a checkpoint the weights are fresh (random,
`RAFTStereoConfig.realtime()` unless `--config-file`), which says nothing about accuracy.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import time

import jax
import numpy as np

from acquisition.synthetic import procedural_scene, render_stereo
from rgbnir_jax import RAFTStereoConfig, StereoModel, load_stereo_model
from rgbnir_jax.training.checkpointing import read_run_state
from rgbnir_jax.training.config import architecture
from rgbnir_jax.training.config_file import load_config

KS = (1, 2, 3, 4, 5, 6, 8, 10, 12, 16, 20, 24, 32)


def camera_pan_sequence(frames: int, height: int, width: int, shift: int, seed: int = 0) -> list[tuple]:
    """`frames` (left, right, disparity) of a camera panning `shift` px per frame: uint8 (1, H, W, 3) views
    and the (1, H, W) float32 ground-truth disparity in pixels."""
    wide = width + shift * (frames - 1)
    scene = procedural_scene(seed, height, wide)
    views = render_stereo(jax.random.key(seed), scene, "day")
    gt = np.asarray(scene["disparity_left"], np.float32)
    window = lambda x, t: np.asarray(x)[None, :, t * shift:t * shift + width]
    return [(window(views["rgb_left"], t), window(views["rgb_right"], t), window(gt, t)) for t in range(frames)]


def _epe(prediction, gt) -> float:
    return float(np.mean(np.abs(np.asarray(prediction) - gt)))


def _latency(model, left, right, iters: int, repeats: int = 15, **kw) -> float:
    jax.block_until_ready(model.disparity(left, right, iters, **kw))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(model.disparity(left, right, iters, **kw))
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def measure(model: StereoModel, sequence: list[tuple], max_iters: int = 32, ks=KS) -> dict:
    """EPE of the cold start per iteration and of the warm-started chains per k; the k needed; frames/s."""
    cold = [np.asarray(model.predictions(l, r, max_iters)) for l, r, _ in sequence]
    cold_curve = [float(np.mean([_epe(c[i], gt) for c, (_, _, gt) in zip(cold[1:], sequence[1:])]))
                  for i in range(max_iters)]
    warm = {}
    for k in (k for k in ks if k <= max_iters):
        previous, errors = np.maximum(cold[0][-1], 0.0), []
        for left, right, gt in sequence[1:]:
            prediction = np.asarray(model.predictions(left, right, max_iters, init=previous))[k - 1]
            errors.append(_epe(prediction, gt))
            previous = np.maximum(prediction, 0.0)  # raw predictions can be negative; init may not
        warm[k] = float(np.mean(errors))
    target = cold_curve[-1]
    needed = next((k for k in sorted(warm) if warm[k] <= target), None)
    best = int(np.argmin(cold_curve))  # a weak model's EPE can grow again with more iterations
    needed_best = next((k for k in sorted(warm) if warm[k] <= cold_curve[best]), None)
    left, right, _ = sequence[1]
    init = cold[0][-1]
    cold_s = _latency(model, left, right, max_iters)
    fps = {k: 1.0 / _latency(model, left, right, k, init=init) for k in warm}
    return {"cold_epe_per_iteration": cold_curve, "warm_epe_per_k": warm, "target_epe": target,
            "iterations_needed": needed, "cold_best_iteration": best + 1, "cold_best_epe": cold_curve[best],
            "iterations_needed_for_best": needed_best, "cold_s": cold_s, "cold_fps": 1.0 / cold_s,
            "warm_fps_per_k": fps, "warm_fps": fps.get(needed)}


def load_model(checkpoint: str | None, config_file: str | None) -> StereoModel:
    """A StereoModel from a checkpoint source or a training workdir (see the module doc)."""
    config = None if checkpoint else RAFTStereoConfig.realtime()  # a checkpoint's own is guessed from it
    if config_file:
        config = architecture(load_config(config_file))
    path = pathlib.Path(checkpoint) if checkpoint else None
    if path is not None and (path / "checkpoints").is_dir():
        if config is None:
            raise ValueError(f"checkpoint {path} is a training workdir: pass its --config-file")
        state = read_run_state(path)[1]
        variables = {"params": state["params"], **state["model_state"]}
        return StereoModel(config, jax.tree_util.tree_map(jax.numpy.asarray, variables))
    return load_stereo_model(checkpoint, config)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.warm_start", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="checkpoint source or training workdir (default: fresh weights)")
    parser.add_argument("--config-file", help="training config file whose model section is the architecture "
                                              "(default: guessed from the checkpoint, or the realtime one)")
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--size", type=int, nargs=2, default=(96, 128), metavar=("H", "W"))
    parser.add_argument("--shift", type=int, default=2, help="camera pan per frame, pixels")
    parser.add_argument("--max-iters", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="also write the results to this JSON file")
    args = parser.parse_args(argv)
    if args.frames < 2 or args.shift < 0:
        raise ValueError(f"--frames must be >= 2 and --shift >= 0, got {args.frames}, {args.shift}")
    model = load_model(args.checkpoint, args.config_file)
    result = measure(model, camera_pan_sequence(args.frames, *args.size, args.shift, args.seed), args.max_iters)
    print(f"# {model!r}\n# {args.frames} frames {args.size[0]}x{args.size[1]}, pan {args.shift} px/frame")
    print("cold EPE by iteration: " + ", ".join(f"{i + 1}: {e:.3f}" for i, e in
                                                enumerate(result["cold_epe_per_iteration"])))
    print("warm EPE by k: " + ", ".join(f"{k}: {e:.3f}" for k, e in result["warm_epe_per_k"].items()))
    print("warm frames/s by k: " + ", ".join(f"{k}: {f:.1f}" for k, f in result["warm_fps_per_k"].items()))
    warm_fps = result["warm_fps"]
    print(f"cold start at {args.max_iters} iterations: EPE {result['target_epe']:.3f} px, "
          f"{result['cold_fps']:.2f} frames/s; warm start reaches it at k = {result['iterations_needed']}"
          + (f": {warm_fps:.2f} frames/s" if warm_fps else ""))
    print(f"cold start's best: EPE {result['cold_best_epe']:.3f} px at iteration {result['cold_best_iteration']}; "
          f"warm start reaches it at k = {result['iterations_needed_for_best']}")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
