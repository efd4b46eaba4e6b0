"""What a run leaves in its workdir besides checkpoints: `config.json` (resolved config), `run.json` (the
devices, parameter counts, resumed step, and the precision and kernel set the run computes with), `git.txt`
(the revision and whether the tree was dirty), `metrics.jsonl` (one JSON object per logged step, at least `step`
and `loss`), TensorBoard event files under `tb/`, and a tqdm progress bar with loss and throughput.
Only process 0 writes; the others log nothing.

A resumed run continues `metrics.jsonl` from its checkpoint's step: rows an earlier invocation logged after
that step (it stopped or crashed before its next checkpoint) are dropped first, by writing the kept rows to
a new file that replaces the old one in one rename, so the log never holds a step twice and never loses an
earlier row; TensorBoard is told to hide those steps of the earlier event files the same way.
"""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys
import time

import jax
from tqdm import tqdm

from rgbnir_jax.files.atomic import write_atomically

__all__ = ["RunLogger", "git_revision"]


def git_revision(repo: str | pathlib.Path | None = None) -> str:
    """`<sha>` (+ ` (dirty)`) of the checkout this code runs from, or 'unknown'."""
    repo = pathlib.Path(repo or pathlib.Path(__file__).resolve().parents[2])
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=repo, capture_output=True, text=True,
                               timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (sha or "unknown") + (" (dirty)" if dirty else "")


def _tensorboardx():
    """tensorboardX's `EventsWriter`, `Event`, `SessionLog` and `Summary`, imported without torch.

    tensorboardX's writer module imports torch whenever torch is installed (the `.[torch]` extra), only to
    accept torch tensors, which this logger never passes: importing torch slows every training process's start
    and enlarges its resident memory (docs/performance.md).  While tensorboardX is imported,
    `sys.modules["torch"] = None` makes that `import torch` fail as if torch were absent; a torch imported before
    or after is untouched."""
    block = "torch" not in sys.modules
    if block:
        sys.modules["torch"] = None
    try:
        from tensorboardX.event_file_writer import EventsWriter
        from tensorboardX.proto.event_pb2 import Event, SessionLog
        from tensorboardX.proto.summary_pb2 import Summary
    finally:
        if block and sys.modules.get("torch", False) is None:
            del sys.modules["torch"]
    return EventsWriter, Event, SessionLog, Summary


class EventFile:
    """A TensorBoard event file of scalars under `logdir`, written and flushed in the calling thread.

    (tensorboardX's `SummaryWriter` writes from a thread of its own and flushes once more at exit: on a full
    disk both printed tracebacks after the run had reported the error.)  `purge_step` > 0 makes TensorBoard
    hide the events of the folder's earlier files from that step on (what a resumed run logs again)."""

    def __init__(self, logdir: pathlib.Path, purge_step: int = 0):
        events_writer, self._event, session_log, self._summary = _tensorboardx()
        logdir.mkdir(parents=True, exist_ok=True)
        self._writer = events_writer(str(logdir / "events"))
        if purge_step:
            self._writer.write_event(self._event(step=purge_step, wall_time=time.time(),
                                                 session_log=session_log(status=session_log.START)))
            self._writer.flush()

    def add_scalars(self, step: int, values: dict[str, float], prefix: str = "train/") -> None:
        value = self._summary.Value
        summary = self._summary(value=[value(tag=prefix + k, simple_value=v) for k, v in values.items()])
        self._writer.write_event(self._event(step=int(step), wall_time=time.time(), summary=summary))
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


def drop_rows_after(path: pathlib.Path, step: int) -> int:
    """Remove the rows of the JSON-lines log `path` whose `step` is above `step` (and a last line cut short
    by a crash); the other lines stay as they were, in order, and the file is replaced in one rename
    (`write_atomically`).  Returns how many lines were dropped (0: `path` is left untouched)."""
    if not path.exists():
        return 0
    lines = path.read_text().splitlines(keepends=True)
    kept = []
    for i, line in enumerate(lines):
        try:
            row = json.loads(line)
        except ValueError:  # only the last line can be cut short; any other one is kept as it is
            if i < len(lines) - 1 or line.endswith("\n"):
                kept.append(line)
            continue
        if not (isinstance(row, dict) and isinstance(row.get("step"), int) and row["step"] > step):
            kept.append(line if line.endswith("\n") else line + "\n")
    if kept == lines:
        return 0
    write_atomically(path, "".join(kept))
    return len(lines) - len(kept)


def _plain(x):
    x = float(x)
    return x if math.isfinite(x) else None


class RunLogger:
    """Writes the run's records; `log(step, metrics)` takes host scalars."""

    def __init__(self, workdir: str | pathlib.Path, *, total_steps: int, start_step: int, batch_size: int,
                 progress: bool = True):
        self.workdir = pathlib.Path(workdir)
        self.primary = jax.process_index() == 0
        self.batch_size = batch_size
        self.bar = self.tb = self.file = None
        self.dropped = 0  # rows of metrics.jsonl dropped on resume (process 0)
        self._t, self._s = time.perf_counter(), start_step
        if not self.primary:
            return
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.path = self.workdir / "metrics.jsonl"
        self.dropped = drop_rows_after(self.path, start_step)
        self.file = open(self.path, "a")
        self.tb = EventFile(self.workdir / "tb", purge_step=start_step + 1)  # earlier files' later steps hidden
        if progress:
            self.bar = tqdm(total=total_steps, initial=start_step, desc="train", unit="step", dynamic_ncols=True)

    def write_run_info(self, config_json: str, info: dict) -> None:
        if not self.primary:
            return
        for name, text in (("config.json", config_json), ("git.txt", git_revision() + "\n"),
                           ("run.json", json.dumps(info, indent=1) + "\n")):
            write_atomically(self.workdir / name, text)

    def advance(self, n: int = 1) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def log(self, step: int, metrics: dict) -> None:
        """Record the metrics of `step` (the number of updates done); adds `samples_per_s`."""
        now = time.perf_counter()
        rate = (step - self._s) * self.batch_size / max(now - self._t, 1e-9)
        self._t, self._s = now, step
        row = {"step": int(step), **{k: _plain(v) for k, v in metrics.items()}, "samples_per_s": rate}
        if not self.primary:
            return
        try:
            self.file.write(json.dumps(row) + "\n")
            self.file.flush()
        except OSError as err:  # a full disk: name the file
            raise OSError(err.errno, err.strerror, str(self.path)) from err
        self.tb.add_scalars(step, {k: v for k, v in row.items() if k != "step" and v is not None})
        if self.bar is not None:
            self.bar.set_postfix(loss=f"{row['loss']:.4g}" if row["loss"] is not None else "nan",
                                 samples_s=f"{rate:.2f}", refresh=False)

    def message(self, text: str) -> None:
        if not self.primary:
            return
        if self.bar is not None:
            self.bar.write(text)
        else:
            print(text, flush=True)

    def close(self) -> None:
        """Close the progress bar, the event file and `metrics.jsonl` (that one even when the event file fails)."""
        if not self.primary:
            return
        if self.bar is not None:
            self.bar.close()
        try:
            self.tb.close()
        finally:
            self.file.close()
