"""Checkpoints of a run with orbax: the `TrainState` and the data iterator's state, saved together under
`workdir/checkpoints/<step>`, the last `keep` kept.  Orbax writes into a temporary folder and renames it when
complete, so an interrupted save never leaves a half checkpoint that would be resumed from (the next run
removes the temporary folder).

A checkpoint damaged afterwards (a truncated or deleted file) is not resumed from: `restore_newest_intact`
tries the steps newest first and resumes from the first that restores, moving the damaged newer ones aside
into `workdir/checkpoints.damaged/` (kept, never deleted; they would block the next saves of those steps).
When no step restores, nothing is moved and the newest one's error is raised.  A save that fails (a full
disk) raises one `CheckpointSaveError` (an OSError) naming the step and the cause.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import io
import logging
import pathlib
import shutil
import sys
import time
from typing import Any, Iterator

import jax
import orbax.checkpoint as ocp

__all__ = ["Checkpointer", "CheckpointSaveError", "Restored", "abstract_like", "read_run_state"]

DAMAGED_DIR = "checkpoints.damaged"


class CheckpointSaveError(OSError):
    """Saving a checkpoint failed (e.g. the disk is full); the earlier checkpoints are intact."""

    def __str__(self) -> str:
        return str(self.strerror)


@dataclasses.dataclass
class Restored:
    """What `restore_newest_intact` resumed from: the state, the data state, the step, and the newer steps
    that could not be restored (step -> error) with where they were moved."""

    state: Any
    data_state: dict
    step: int
    damaged: dict[int, str]
    moved_to: pathlib.Path | None


def _cause(err: BaseException) -> BaseException:
    """The innermost OSError behind an error (orbax wraps its writers' errors), else the error itself;
    tensorstore's own message for a full disk becomes an OSError(ENOSPC)."""
    seen = err
    while seen is not None:
        if isinstance(seen, OSError):
            return seen
        if "No space left on device" in str(seen) or "os_error_code='28'" in str(seen):
            return OSError(errno.ENOSPC, "No space left on device")
        seen = seen.__cause__ or seen.__context__
    return err


def _tree_bytes(tree: Any) -> int:
    return int(sum(getattr(x, "nbytes", 0) for x in jax.tree_util.tree_leaves(tree)))


def _unretrieved(record: logging.LogRecord) -> bool:
    """False for asyncio's 'Task exception was never retrieved' (dropped by the filter it is in)."""
    return not record.getMessage().startswith(("Task exception was never retrieved",
                                               "Future exception was never retrieved"))


@contextlib.contextmanager
def _quiet_writers(settle_s: float = 1.0) -> Iterator[None]:
    """Orbax's writer threads log each failure with a traceback, and tensorstore's pending callbacks print
    "Event loop is closed" tracebacks (hundreds after a full disk); the save reports the failure once instead.

    Stderr is held for the save and written out when it succeeds; after a failure the held text is dropped
    once the pending callbacks had `settle_s` to finish, and from then on asyncio's logger drops its 'Task
    exception was never retrieved' tracebacks: orbax's writer tasks that failed alongside, logged whenever
    they are garbage-collected (at exit, after the one line reporting the failure)."""
    logger = logging.getLogger("absl")
    level, stderr, held = logger.level, sys.stderr, io.StringIO()
    logger.setLevel(logging.CRITICAL)
    sys.stderr = held
    try:
        yield
    except BaseException:
        asyncio_logger = logging.getLogger("asyncio")
        if _unretrieved not in asyncio_logger.filters:
            asyncio_logger.addFilter(_unretrieved)
        time.sleep(settle_s)
        raise
    else:
        stderr.write(held.getvalue())
    finally:
        sys.stderr = stderr
        logger.setLevel(level)


def _short(err: BaseException) -> str:
    lines = str(err).strip().splitlines()
    return f"{type(err).__name__}: {' '.join(lines[0].split())[:200]}" if lines else type(err).__name__


class Checkpointer:
    """Periodic save / resume of `(state, data_state)` in `directory`."""

    def __init__(self, directory: str | pathlib.Path, *, keep: int = 3):
        self.directory = pathlib.Path(directory).absolute()
        self.keep = keep
        self.manager = self._open()

    def _open(self) -> ocp.CheckpointManager:
        # cleanup: what an interrupted save left (`<step>.orbax-checkpoint-tmp`) goes when a run opens them
        options = ocp.CheckpointManagerOptions(max_to_keep=self.keep, create=True, cleanup_tmp_directories=True,
                                               enable_async_checkpointing=False)
        return ocp.CheckpointManager(self.directory, options=options, item_names=("state", "data"))

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def save(self, step: int, state: Any, data_state: dict) -> None:
        """Save at `step` (blocking); the caller has checked that `state` is finite.

        A disk without room for the state (its size plus 10 %) is refused before orbax starts writing."""
        latest = [s for s in self.manager.all_steps() if s != int(step)]
        where = f"the latest intact checkpoint is step {max(latest)}" if latest else "no checkpoint was saved before"
        need = int(_tree_bytes(state) * 1.1) + (1 << 20)
        free = shutil.disk_usage(self.directory).free
        if free < need:
            raise CheckpointSaveError(errno.ENOSPC, f"no room for checkpoint step {step} in {self.directory}: "
                                      f"{need / 1e6:.1f} MB needed, {free / 1e6:.1f} MB free; {where}")
        try:
            with _quiet_writers():
                self.manager.save(int(step), args=ocp.args.Composite(
                    state=ocp.args.StandardSave(state), data=ocp.args.JsonSave(data_state)), force=True)
                self.manager.wait_until_finished()
        except Exception as err:  # noqa: BLE001 -- orbax wraps the writer's OSError in its own errors
            cause = _cause(err)
            raise CheckpointSaveError(getattr(cause, "errno", None) or 0, f"saving checkpoint step {step} in "
                                      f"{self.directory} failed ({_short(cause)}); {where}") from err

    def restore(self, abstract_state: Any, step: int | None = None) -> tuple[Any, dict, int]:
        """The state (with `abstract_state`'s shapes, dtypes and shardings), the data state and the step."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.directory}")
        restored = self.manager.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract_state), data=ocp.args.JsonRestore()))
        return restored["state"], dict(restored["data"]), int(step)

    def restore_newest_intact(self, abstract_state: Any) -> Restored | None:
        """Resume from the newest checkpoint that restores (module doc); None when there is none at all."""
        steps = sorted(self.manager.all_steps(), reverse=True)
        if not steps:
            return None
        damaged: dict[int, str] = {}
        for step in steps:
            try:
                state, data_state, step = self.restore(abstract_state, step)
            except Exception as err:  # noqa: BLE001 -- any unreadable checkpoint: try the previous one
                damaged[step] = _short(err)
                continue
            moved = self._move_aside(list(damaged)) if damaged else None
            return Restored(state, data_state, step, damaged, moved)
        newest = steps[0]
        raise ValueError(f"no checkpoint in {self.directory} can be restored (steps {steps}); the newest, step "
                         f"{newest}: {damaged[newest]}. A changed config? Use the run's own config or a new "
                         "--workdir")

    def _move_aside(self, steps: list[int]) -> pathlib.Path:
        """Move the given step folders to `checkpoints.damaged/` beside the checkpoints, then reopen."""
        target = self.directory.parent / DAMAGED_DIR
        target.mkdir(exist_ok=True)
        self.manager.close()
        for step in steps:
            source = self.directory / str(step)
            if source.exists():
                name, n = str(step), 1
                while (target / name).exists():
                    name, n = f"{step}.{n}", n + 1
                source.rename(target / name)
        self.manager = self._open()
        return target

    def close(self) -> None:
        self.manager.close()


def read_run_state(workdir: str | pathlib.Path, step: int | None = None) -> tuple[int, dict]:
    """`(step, state)` of run `workdir`'s checkpoint `step` (default the latest): the saved `TrainState` as a
    dict of host arrays (`params`, `model_state`, ...).  FileNotFoundError when there is none, ValueError
    naming the step when it cannot be read."""
    folder = pathlib.Path(workdir) / "checkpoints"
    manager = ocp.CheckpointManager(folder.absolute(), item_names=("state", "data"))
    try:
        step = manager.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"{folder}: no checkpoint")
        try:
            state = manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore()))["state"]
        except Exception as err:  # noqa: BLE001 -- a damaged or partial checkpoint folder
            raise ValueError(f"{folder / str(step)}: checkpoint step {step} cannot be read "
                             f"({type(err).__name__}: {' '.join(str(err).split())[:200]}); pick an intact one "
                             "with --step") from err
    finally:
        manager.close()
    return int(step), state


def abstract_like(tree: Any) -> Any:
    """`ShapeDtypeStruct`s (with shardings) of a concrete tree, as orbax's restore target."""
    return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), tree)
