"""The evaluation's resume bookkeeping (the files are `runner.py`'s): whether `out` holds the same run
(`run.json`), which earlier records still stand (those of changed frames are taken out), and what is left to
compute (`Progress`).
"""

from __future__ import annotations

import json
import pathlib
import shutil
from typing import Callable

from rgbnir_jax.files.atomic import write_atomically

from . import metrics
from .frames import frame_fingerprints, frame_list_digest, frame_paths
from .methods import Method
from .records import FRAMES_FILE, changed_frames, drop_frames, read_records

__all__ = ["RUN_FILE", "FIGDATA", "Progress", "changed_leaves", "setting_differences", "prepare_out", "drop_changed", "start_run"]
RUN_FILE = "run.json"
FIGDATA = "figdata"


def changed_leaves(old, new, path: tuple = ()) -> list[tuple[tuple, object, object]]:
    """(key path, old value, new value) of every leaf where two JSON values differ, nested dicts walked (a key
    on one side only is None on the other), in sorted key order."""
    if isinstance(old, dict) and isinstance(new, dict):
        return [leaf for key in sorted(set(old) | set(new), key=str)
                for leaf in changed_leaves(old.get(key), new.get(key), (*path, key))]
    return [] if old == new else [(path, old, new)]


def setting_differences(old, new, prefix: str = "") -> list[str]:
    """'prefix key: old then, new now' for every leaf where two JSON values differ (`changed_leaves`)."""
    show = lambda v: (v[:19] + "...") if isinstance(v, str) and v.startswith("sha256:") else v  # noqa: E731
    return [f"{' '.join(map(str, (prefix, *path) if prefix else path)) or 'value'}: {show(o)!r} then, "
            f"{show(n)!r} now" for path, o, n in changed_leaves(old, new)]


def prepare_out(out: pathlib.Path, info: dict, methods: dict[str, dict], fresh: bool) -> None:
    """Check that `out`'s earlier records were made by the same run (`info`: the dataset, its frames, the settings;
    `methods`: each method's parameters, which must match where `out` has the method), then write `run.json`
    with the new methods added.  `fresh`: the records, their temporary and the figure data are removed first."""
    out.mkdir(parents=True, exist_ok=True)
    run_path, frames_path = out / RUN_FILE, out / FRAMES_FILE
    if fresh:
        frames_path.unlink(missing_ok=True)
        frames_path.with_name(FRAMES_FILE + ".tmp").unlink(missing_ok=True)
        shutil.rmtree(out / FIGDATA, ignore_errors=True)
    recorded = {}
    if frames_path.exists() and frames_path.stat().st_size:
        if not run_path.exists():
            raise ValueError(f"out: {out} holds {FRAMES_FILE} but no {RUN_FILE} saying how it was made; pass "
                             "--fresh or another --out")
        old = json.loads(run_path.read_text())
        if (old.get("dataset"), old.get("frames")) != (info["dataset"], info["frames"]):
            raise ValueError(f"out: {out} holds results of {old.get('dataset')!r} ({old.get('frames')} frames), "
                             f"not of {info['dataset']!r} ({info['frames']} frames); pass --fresh or another --out")
        diffs = setting_differences({k: old.get(k) for k in ("frame_list", "settings")},
                                    {k: info[k] for k in ("frame_list", "settings")})
        recorded = old.get("methods") or {}
        for name in sorted(set(recorded) & set(methods)):
            diffs += setting_differences(recorded[name], methods[name], name)
        if diffs:
            shown = "; ".join(diffs[:4]) + (f"; and {len(diffs) - 4} more" if len(diffs) > 4 else "")
            raise ValueError(f"out: {out} holds results made with other settings ({shown}); pass --fresh to "
                             "start over, or another --out")
    write_atomically(run_path, json.dumps({**info, "methods": {**recorded, **methods}}, indent=1))


def drop_changed(out: pathlib.Path, records: list[dict], fingerprints, names, say) -> list[dict]:
    """`records` less those of frames whose files changed since they were made (`records.changed_frames`),
    which are taken out of `frames.jsonl` with their figure data, and said so; returns the records kept."""
    changed, unverified = changed_frames(records, fingerprints)
    if not changed | unverified:
        return records
    records = drop_frames(out / FRAMES_FILE, records, changed | unverified)
    for meta in sorted((out / FIGDATA).glob("*/meta.json")):
        if json.loads(meta.read_text())["index"] in changed | unverified:
            shutil.rmtree(meta.parent)

    def shown(indices: set[int]) -> str:
        first = ", ".join(names[i] if names else f"frame {i}" for i in sorted(indices)[:3])
        return first + (f" and {len(indices) - 3} more" if len(indices) > 3 else "")
    if changed:
        say(f"{len(changed)} frame{'s' * (len(changed) != 1)} changed since the last run, evaluated again: "
            f"{shown(changed)}")
    if unverified:
        say(f"{len(unverified)} frame{'s' * (len(unverified) != 1)} with records that do not say which files "
            f"they were made from (an older eval.py), evaluated again: {shown(unverified)}")
    return records


class Progress:
    """What the records say: per frame index the methods with a record (`*`: unreadable), and per method the
    statistics of its results so far (the progress bar's running numbers)."""

    def __init__(self, records: list[dict] = ()):
        self.done: dict[int, set] = {}
        self.running: dict[str, dict[str, list]] = {}
        for record in records:
            self.add(record)

    def add(self, record: dict) -> None:
        self.done.setdefault(record["index"], set()).add(record.get("method", "*"))
        if record["kind"] == "result":
            slot = self.running.setdefault(record["method"], {"disparity": [], "depth": []})
            for key in ("disparity", "depth"):
                if record[key]:
                    slot[key].append(record[key])

    def todo(self, index: int, methods: list[Method]) -> list[Method] | None:
        """The methods with no record on frame `index`; None when the frame is recorded as unreadable."""
        have = self.done.get(index, set())
        return None if "*" in have else [m for m in methods if m.name not in have]

    def frames_done(self, methods: list[Method], n: int) -> int:
        """Frames of `range(n)` whose records need no work: unreadable ones, or every method's result there."""
        return sum(1 for i in range(n) if not self.todo(i, methods))

    def postfix(self, methods: list[Method]) -> str:
        """Running pooled numbers of the first five methods: `raft-rgb 0.85 px EPE` with dense ground truth, else
        `raft-rgb 6.70 m RMSE` (depth)."""
        out = []
        for m in methods[:5]:
            r = self.running.get(m.name)
            if not r:
                continue
            if r["disparity"]:
                epe = metrics.finish_disparity(metrics.pool_stats(r["disparity"]))["disp_mae"]
                out.append(f"{m.name} {epe:.2f} px EPE")
            elif r["depth"]:
                rmse = metrics.finish_depth(metrics.pool_stats(r["depth"]))["depth_rmse"]
                out.append(f"{m.name} {rmse:.2f} m RMSE")
        return ", ".join(out)


def start_run(out: pathlib.Path, dataset, runner, methods: list[Method], *, identity: str, settings: dict,
              fresh: bool, say: Callable[[str], None]) -> tuple[Progress, list | None]:
    """Check and record the run in `out` (`prepare_out`), take out the records of changed frames and say how much
    a resumed run reuses; returns the progress so far and the frames' fingerprints (None: files unknown)."""
    names = frame_paths(dataset)
    info = {"dataset": identity, "frames": len(dataset), "frame_list": frame_list_digest(names),
            "settings": settings}
    parameters = {m.name: runner.parameters(m) if hasattr(runner, "parameters") else {} for m in methods}
    prepare_out(out, info, parameters, fresh)
    fingerprints = frame_fingerprints(dataset)
    records = drop_changed(out, read_records(out / FRAMES_FILE), fingerprints, names, say)
    progress = Progress(records)
    if records:
        reused = progress.frames_done(methods, len(dataset))
        say(f"resuming {out}: {reused} of {len(dataset)} frames already evaluated (their results in "
            f"{FRAMES_FILE} are reused), {len(dataset) - reused} to go")
    return progress, fingerprints
