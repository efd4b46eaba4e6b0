"""The evaluation loop: frames x methods, one record per (frame, method) appended as it is computed.

`scoring.py` makes each record (pure); `resume.py` checks `run.json`, takes out the records of frames whose
files changed and says what is left; `records.py` reads and appends `frames.jsonl`.  Files under `out/`:
- `run.json`: the dataset's identity, frame count and frame-list digest, the run-wide settings (maximum depth,
  the learned fusion's batching, the caller's) and per method every parameter that changes its numbers
  (`MethodRunner.parameters`).  A rerun into `out` is the same run or refused naming what differs, unless
  `fresh=True` (which removes only what this module wrote); methods new to `out` are added.
- `frames.jsonl`: one record per line, synced after each.  Kinds: `result` (index, frame_id, condition,
  method, the `disparity` / `depth` statistics of `metrics.py` and the `benchmark` ones of
  `benchmark_metrics.py`, each or None, seconds, extra), `bad_frame` (an unreadable frame and its error),
  `method_error`; each with `inputs`, the frame's fingerprint, where the dataset's files are known.  A rerun
  computes only the missing (frame, method) pairs.
- `figdata/<condition>/`: the inputs, ground truth and every method's disparity of the condition's first frame
  (`.npy`, for `figures.py`), written before the frame's records.
"""

from __future__ import annotations

import json
import pathlib
import time
from typing import Callable

import numpy as np
from tqdm import tqdm

from rgbnir_jax.out_of_memory import is_out_of_memory

from . import metrics
from .methods import Method, MethodRunner, WeightsError
from .records import FRAMES_FILE, RecordsError, append_record, read_records
from .resume import FIGDATA, start_run
from .scoring import bad_frame_record, condition_of, method_error_record, result_record

__all__ = ["evaluate", "read_records", "RecordsError", "FRAMES_FILE"]
CURRENT: dict[str, str] = {}  # the frame being evaluated, for an out-of-memory message


def _figure_dir(out: pathlib.Path, frame: dict, index: int) -> pathlib.Path | None:
    """figdata/<condition>/ when `frame` is (or becomes) its condition's figure frame, else None."""
    folder = out / FIGDATA / condition_of(frame)
    meta = folder / "meta.json"
    if meta.exists():
        return folder if json.loads(meta.read_text())["index"] == index else None
    folder.mkdir(parents=True, exist_ok=True)
    np.save(folder / "rgb.npy", np.asarray(frame["rgb_left"]))
    if "nir_left" in frame:  # the RGB benchmarks have none
        np.save(folder / "nir.npy", np.asarray(frame["nir_left"]))
    np.save(folder / "gt.npy", np.asarray(frame.get("disparity", np.full(np.shape(frame["rgb_left"])[:2],
                                                                          np.nan)), np.float32))
    meta.write_text(json.dumps({"index": index, "frame_id": str(frame["frame_id"])}))
    return folder


def _save_figure(fig: pathlib.Path, method: Method, pred: np.ndarray, cache: dict) -> None:
    """The figure frame's disparity of `method` and, for a fused input, that input image."""
    np.save(fig / f"method_{method.name}.npy", pred)
    if method.input and method.input not in ("rgb", "nir"):
        np.save(fig / f"input_{method.input}.npy", cache[method.input][0])


def _say_method(bar, shapes: set, method: Method, frame: dict) -> None:
    """`eval: METHOD` on the bar, with `(compiling for H x W)` the first time a network or jnp fusion runs at
    that size in this process (`shapes` holds the (method, size) pairs run so far)."""
    shape = (method.name, np.shape(frame["rgb_left"])[:2])
    if shape in shapes:
        return
    shapes.add(shape)
    compiles = bool(method.needs) or method.input not in (None, "rgb", "nir")
    bar.set_description_str(f"eval: {method.name}" + (
        f" (compiling for {shape[1][0]} x {shape[1][1]})" if compiles else ""), refresh=True)


def evaluate(dataset, runner: MethodRunner, methods: list[Method], out, *, identity: str, fresh: bool = False,
             progress: bool = True, on_frame: Callable[[dict, dict], None] | None = None,
             max_depth_m: float = metrics.DEFAULT_MAX_DEPTH_M, settings: dict | None = None,
             say: Callable[[str], None] = print) -> list[dict]:
    """Evaluate `methods` on every frame of `dataset`, resuming from `out/frames.jsonl`; returns all records, in
    frame order.

    Args:
      dataset: `len()` and `[i]` -> item of the data contract; an item that raises (DataError, OSError,
        ValueError) is counted as unreadable.
      runner: computes disparities (methods it lacks weights for must be filtered out before).
      out: output folder.  identity: names the dataset in `run.json`.  fresh: discard earlier records.
      on_frame: called as `on_frame(frame, input_cache)` on each loaded frame (e.g. to export fused images);
        when given, frames whose results are all there are still loaded.
      max_depth_m: the depth metrics' maximum depth in metres (`metrics` module doc); None or inf: no cap.
      settings: more run-wide settings that change numbers (JSON-able), recorded and compared with `run.json`.
      say: receives the lines saying how many frames a resumed run reuses and which it evaluates again
        because their files changed.
    Raises ValueError (nothing computed) when `out` holds records of another run (module doc).
    """
    out = pathlib.Path(out)
    if max_depth_m is None:  # no cap (the paper's rule): recorded as null, never as JSON's non-standard Infinity
        max_depth_m = float("inf")
    settings = {"max_depth_m": None if np.isinf(float(max_depth_m)) else float(max_depth_m),
                "learned_fusion": getattr(runner, "learned_fusion", "pair"), **(settings or {})}
    state, fingerprints = start_run(out, dataset, runner, methods, identity=identity, settings=settings,
                                   fresh=fresh, say=say)
    shapes: set = set()  # (method, frame size) run in this process: a new one compiles first
    with open(out / FRAMES_FILE, "a") as f, tqdm(total=len(dataset), desc="eval", unit="frame",
                                                  disable=not progress, dynamic_ncols=True) as bar:
        # the bar is closed (its line ended) before any error or Ctrl-C message is printed
        for index in range(len(dataset)):
            todo = state.todo(index, methods)
            if todo is None or (not todo and on_frame is None):
                bar.update(1)
                continue
            fingerprint = None if fingerprints is None else fingerprints[index]
            try:
                frame = dataset[index]
            except (ValueError, OSError, KeyError, IndexError, TypeError) as err:  # DataError is a ValueError;
                # IndexError / TypeError: a malformed array in the frame's files (e.g. a calibration matrix)
                append_record(f, bad_frame_record(index, err, fingerprint))
                bar.update(1)
                continue
            cache: dict = {}
            CURRENT["frame"] = (f"the {np.shape(frame['rgb_left'])[0]} x {np.shape(frame['rgb_left'])[1]} frame "
                                f"{frame['frame_id']}")
            fig = _figure_dir(out, frame, index)
            for method in todo:
                _say_method(bar, shapes, method, frame)
                start = time.perf_counter()
                try:
                    pred, extra = runner.disparity(method, frame, cache)
                except Exception as err:  # noqa: BLE001 -- one failing method must not end the evaluation
                    if is_out_of_memory(err) or isinstance(err, WeightsError):  # ... but running out of memory
                        raise  # ends it (every method would), and so do weights that do not load
                    append_record(f, method_error_record(frame, index, method.name, err, fingerprint))
                    continue
                record = result_record(frame, index, method.name, pred, extra, time.perf_counter() - start,
                                       max_depth_m=max_depth_m, fingerprint=fingerprint)
                if fig is not None:
                    _save_figure(fig, method, pred, cache)
                append_record(f, record)
                state.add(record)
            if on_frame is not None:
                on_frame(frame, cache)
            bar.set_description_str("eval", refresh=False)
            bar.set_postfix_str(state.postfix(methods), refresh=False)
            bar.update(1)
    return sorted(read_records(out / FRAMES_FILE), key=lambda r: r["index"])  # a fresh run's order, so its sums
