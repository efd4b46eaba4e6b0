"""The trainer: `train(config, workdir)` builds the task, state, data, sharded step, checkpoints and logs,
resumes from the latest checkpoint in `workdir`, and runs to `config.num_steps`."""

from __future__ import annotations

import contextlib
import dataclasses
import pathlib
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from rgbnir_jax.files.folder_lock import hold_folder
from rgbnir_jax.training import sharding
from rgbnir_jax.training.checkpointing import Checkpointer, abstract_like
from rgbnir_jax.training.config import validate
from rgbnir_jax.training.data import make_training_pipeline, to_device_batch
from rgbnir_jax.training.logging import RunLogger
from rgbnir_jax.training.memory import compile_step
from rgbnir_jax.training.plots import plot_loss_curve
from rgbnir_jax.training.state import create_state, make_optimizer, param_paths, trainable_labels
from rgbnir_jax.training.step import make_train_step
from rgbnir_jax.training.tasks import machine_record, make_task

__all__ = ["train", "NonFiniteError"]


class NonFiniteError(FloatingPointError):
    """The loss or the gradient became NaN or inf; the run stopped without saving the bad state (the command
    lines report it as one line, exit 2)."""


def _count(tree) -> int:
    return int(sum(np.size(x) for x in jax.tree_util.tree_leaves(tree)))


def _latest(ckpt: Checkpointer) -> str:
    step = ckpt.latest_step()
    return "no checkpoint was saved before" if step is None else f"the latest good checkpoint is step {step}"


def _check_finite(state, metrics, ckpt: Checkpointer) -> None:
    bad = int(jax.device_get(state.bad_step))
    if bad >= 0:
        raise NonFiniteError(
            f"non-finite loss or gradient at step {bad} (last metrics: loss={metrics.get('loss')}, "
            f"grad_norm={metrics.get('grad_norm')}); stopping. No update was applied from that step on and nothing "
            f"was saved after it; {_latest(ckpt)}. Lower "
            f"config.optim.learning_rate or config.optim.clip_norm, or check the data, then run again.")


@dataclasses.dataclass
class TrainingSetup:
    """What one run trains: the task, the parameters' trainable labels, the (replicated) initial state, the
    jitted step `step_fn(state, batch) -> (state, metrics)` with the state donated, and the shardings."""

    task: Any
    labels: Any
    state: Any
    step_fn: Any
    replicated: Any
    batch_sharding: Any


def build_training(config) -> TrainingSetup:
    """The task, optimizer (frozen parts, one-cycle schedule, clipping), initial state and sharded step."""
    mesh = sharding.make_mesh()
    rep, split = sharding.replicated(mesh), sharding.batch_sharding(mesh)
    task = make_task(config)
    variables = task.init_variables()
    labels = trainable_labels(variables["params"], frozen=tuple(config.frozen), trainable=tuple(config.trainable))
    optimizer, schedule = make_optimizer(
        labels, learning_rate=config.optim.learning_rate, weight_decay=config.optim.weight_decay,
        total_steps=config.num_steps + config.optim.extra_schedule_steps,
        warmup_fraction=config.optim.warmup_fraction, clip_norm=config.optim.clip_norm)
    state = sharding.put_replicated(create_state(variables, optimizer, config.seed), rep)
    step_fn = make_train_step(loss_fn=task.loss_fn, optimizer=optimizer, schedule=schedule, labels=labels,
                              state_sharding=rep, batch_sharding=split, accum_steps=config.accum_steps)
    return TrainingSetup(task, labels, state, step_fn, rep, split)


def train(config, workdir: str | pathlib.Path, *, stop_after_steps: int = 0) -> list[dict]:
    """Train (or resume) the run of `config` in `workdir`; returns the logged metrics of this invocation.

    `stop_after_steps` > 0 ends this invocation after that many steps, e.g. for a job in fixed time slots: it
    logs the steps since the last logged one and saves a checkpoint at the step it stops, and running again
    resumes there.  On resume, `metrics.jsonl` rows an earlier invocation logged after the restored step (it
    was killed before its next checkpoint) are dropped, so the log holds each step once.  The run holds
    `workdir`'s one-writer lock (`files.folder_lock`; process 0 of a multi-process run): a second run on it
    raises `FolderLockedError` before any work.  It resumes from the newest checkpoint that restores and says
    which.
    """
    validate(config)  # every key, value and path, before any compilation
    workdir = pathlib.Path(workdir)
    d = config.distributed
    sharding.initialize(d.coordinator_address, d.num_processes, d.process_id)
    sharding.check_batch_size(config.batch_size, config.accum_steps)
    with contextlib.ExitStack() as stack:
        if jax.process_index() == 0:
            stack.enter_context(hold_folder(workdir, "train.py"))
        return _train(config, workdir, stop_after_steps)


def _train(config, workdir: pathlib.Path, stop_after_steps: int) -> list[dict]:
    setup = build_training(config)
    batches = iter(make_training_pipeline(config))  # its data section, seed and task (training/data.py)
    ckpt = Checkpointer(workdir / "checkpoints", keep=config.keep_checkpoints)
    run = {"logger": None, "history": [], "t0": 0.0}
    try:
        _steps(config, workdir, stop_after_steps, setup, batches, ckpt, run)
    except BaseException:  # this error is the one reported: the closers' own failures are dropped
        _close_all(_closers(run, ckpt, batches, workdir), raise_first=False)
        raise
    _close_all(_closers(run, ckpt, batches, workdir), raise_first=True)
    return run["history"]


def _steps(config, workdir: pathlib.Path, stop_after_steps: int, setup: TrainingSetup, batches,
           ckpt: Checkpointer, run: dict) -> None:
    """Resume, log the run's records, and run the steps (`run` receives the logger and the history)."""
    labels, state, step_fn, split = setup.labels, setup.state, setup.step_fn, setup.batch_sharding
    start, resumed = 0, ckpt.restore_newest_intact(abstract_like(state))
    if resumed is not None:
        state, start = resumed.state, resumed.step
        batches.set_state(resumed.data_state)

    flat_labels = jax.tree_util.tree_leaves(labels)
    trainable_n = sum(int(np.prod(s.shape)) for s, l in zip(jax.tree_util.tree_leaves(state.params), flat_labels)
                      if l == "trainable")
    logger = run["logger"] = RunLogger(workdir, total_steps=config.num_steps, start_step=start,
                                       batch_size=config.batch_size, progress=config.progress)
    logger.write_run_info(config.to_json_best_effort(indent=1), {
        "processes": jax.process_count(), "devices": jax.device_count(), "local_devices": jax.local_device_count(),
        "platform": jax.devices()[0].platform, "parameters": _count(state.params), "trainable": trainable_n,
        "frozen_paths": [p for p, l in zip(param_paths(state.params), flat_labels) if l == "frozen"],
        "resumed_from": start, **machine_record(setup.task.kernels)})
    logger.message(f"{sharding.describe()}; {_count(state.params) / 1e6:.3f}M parameters "
                   f"({trainable_n / 1e6:.3f}M trainable); starting at step {start}"
                   + (f" (resumed from checkpoint step {start})" if resumed is not None else ""))
    if logger.dropped:
        logger.message(f"dropped {logger.dropped} rows of metrics.jsonl logged after step {start} by an earlier "
                       "run that stopped before its next checkpoint; those steps run again")
    if resumed is not None and resumed.damaged:
        logger.message(f"checkpoint steps {sorted(resumed.damaged)} could not be restored (newest: "
                       f"{resumed.damaged[max(resumed.damaged)]}); moved to {resumed.moved_to}, resumed from the "
                       f"newest intact one, step {start}")

    history, stop = run["history"], config.num_steps
    window, n_window = None, 0
    if stop_after_steps:
        stop = min(stop, start + stop_after_steps)
    run["t0"] = time.perf_counter()
    for step in range(start, stop):
        host = to_device_batch(next(batches))
        batch = sharding.global_batch(host, split)  # this process's rows only
        if step == start:  # compiled ahead, on a trimmed heap (training/memory.py)
            step_fn = compile_step(step_fn, state, batch)
        state, metrics = step_fn(state, batch)
        done = step + 1
        logger.advance()
        # the logged metrics are the means over the steps since the last log (on device, no sync)
        window = metrics if window is None else jax.tree_util.tree_map(jnp.add, window, metrics)
        n_window += 1
        last = done == stop  # the end of the run, or of this invocation (stop_after_steps)
        if done % config.log_every == 0 or last:
            last_lr = float(jax.device_get(metrics["lr"]))
            metrics = {k: float(v) / n_window for k, v in jax.device_get(window).items()}
            metrics["lr"] = last_lr  # the rate of the logged step itself
            window, n_window = None, 0
            _check_finite(state, metrics, ckpt)
            logger.log(done, metrics)
            history.append({"step": done, **metrics})
        if done % config.checkpoint_every == 0 or last:
            _check_finite(state, history[-1] if history else {}, ckpt)
            ckpt.save(done, state, batches.get_state())
    jax.block_until_ready(state)


def _closers(run: dict, ckpt: Checkpointer, batches, workdir: pathlib.Path) -> list[Callable[[], Any]]:
    """What ends an invocation, in order: its summary line and the logs, the checkpoints, the loader's
    threads (which would keep preparing batches at exit) and the loss curve (the logs and the curve only
    once the logs were opened)."""
    logger = run["logger"]
    closers = [] if logger is None else [
        lambda: logger.message(f"{len(run['history'])} logged steps in {time.perf_counter() - run['t0']:.1f} s"),
        logger.close]
    closers.append(ckpt.close)
    if hasattr(batches, "close"):
        closers.append(batches.close)
    if logger is not None and jax.process_index() == 0:
        closers.append(lambda: plot_loss_curve(workdir / "metrics.jsonl", workdir / "loss_curve.png"))
    return closers


def _close_all(closers: list[Callable[[], Any]], *, raise_first: bool) -> None:
    """Run every closer even when one fails; with `raise_first` the first failure is raised, else (an error
    is on its way out already, a full disk say, or Ctrl-C) they are dropped so that error is the one
    reported."""
    failure = None
    for close in closers:
        try:
            close()
        except Exception as err:  # noqa: BLE001 -- every closer gets its turn
            failure = failure or err
    if failure is not None and raise_first:
        raise failure
