"""What a run leaves in its workdir besides checkpoints: `config.json` (resolved config), `git.txt` (the
revision and whether the tree was dirty), `metrics.jsonl` (one JSON object per logged step, at least `step`
and `loss`), TensorBoard event files under `tb/`, and a tqdm progress bar with loss and throughput.
Only process 0 writes; the others log nothing."""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys
import time

import jax
from tqdm import tqdm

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


def _summary_writer(logdir: pathlib.Path):
    """tensorboardX's `SummaryWriter` for `logdir`, imported without torch.

    tensorboardX's writer module imports torch whenever torch is installed (the `.[torch]` extra), only to
    accept torch tensors, which this logger never passes: importing torch slows every training process's start
    and enlarges its resident memory (docs/performance.md).  While tensorboardX is imported,
    `sys.modules["torch"] = None` makes that `import torch` fail as if torch were absent; a torch imported before
    or after is untouched."""
    block = "torch" not in sys.modules
    if block:
        sys.modules["torch"] = None
    try:
        from tensorboardX import SummaryWriter
    finally:
        if block and sys.modules.get("torch", False) is None:
            del sys.modules["torch"]
    return SummaryWriter(str(logdir))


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
        self._t, self._s = time.perf_counter(), start_step
        if not self.primary:
            return
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.file = open(self.workdir / "metrics.jsonl", "a")
        self.tb = _summary_writer(self.workdir / "tb")
        if progress:
            self.bar = tqdm(total=total_steps, initial=start_step, desc="train", unit="step", dynamic_ncols=True)

    def write_run_info(self, config_json: str, info: dict) -> None:
        if not self.primary:
            return
        (self.workdir / "config.json").write_text(config_json)
        (self.workdir / "git.txt").write_text(git_revision() + "\n")
        (self.workdir / "run.json").write_text(json.dumps(info, indent=1) + "\n")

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
        self.file.write(json.dumps(row) + "\n")
        self.file.flush()
        for k, v in row.items():
            if k != "step" and v is not None:
                self.tb.add_scalar(f"train/{k}", v, step)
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
        if not self.primary:
            return
        if self.bar is not None:
            self.bar.close()
        self.tb.close()
        self.file.close()
