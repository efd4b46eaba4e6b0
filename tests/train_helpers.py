"""Shared pieces of the training tests: configs shrunk to CPU-test size, the same settings as `--config.`
flags for subprocess runs, and readers of what a run leaves in its workdir."""

from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import re
import subprocess
import sys

import numpy as np

from conftest import xla_flags
from rgbnir_jax.training.config_file import load_config as load_config_file

REPO = pathlib.Path(__file__).resolve().parents[1]

# The run every tiny-config test shares (in process and as flags): 4 steps of batch 2 on 32x32 crops of 8
# unrendered procedural scenes, shuffled, one refinement iteration, logging every step.
TINY_RUN = {
    "model.hidden_dims": (16, 16, 16), "model.n_downsample": 3, "model.n_gru_layers": 1, "model.corr_levels": 2,
    "model.corr_radius": 2, "model.shared_backbone": True,
    "data.train.num_scenes": 8, "data.train.height": 40, "data.train.width": 48, "data.train.render": False,
    "data.crop": (32, 32), "data.augment": False, "data.shuffle": True,
    "batch_size": 2, "train_iters": 1, "num_steps": 4, "log_every": 1, "checkpoint_every": 2, "progress": False,
}


def load_config(name: str, option: str = ""):
    """`get_config(option)` of configs/NAME.py, read by the trainer's one config reader."""
    return load_config_file(REPO / "configs" / f"{name}.py", option)


def train_command():
    """train.py as a module: its `main(argv)` runs the command in this process."""
    spec = importlib.util.spec_from_file_location("train_command", REPO / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def set_dotted(c, settings: dict):
    for key, value in settings.items():
        *parents, leaf = key.split(".")
        node = c
        for p in parents:
            node = node[p]
        node[leaf] = value
    return c


def tiny_config(**overrides):
    """configs/tiny.py with `TINY_RUN` applied (what the `tiny_flags()` subprocess runs), then `overrides`."""
    return set_dotted(load_config("tiny"), {**TINY_RUN, **overrides})


def _flag(value) -> str:
    if isinstance(value, tuple):
        return "(" + ",".join(str(v) for v in value) + ")"
    return str(value)


def tiny_flags(**overrides) -> list[str]:
    return [f"--config.{k}={_flag(v)}" for k, v in {**TINY_RUN, **overrides}.items()]


def launch_train(args: list[str], env_extra: dict) -> subprocess.Popen:
    """`python train.py --config configs/tiny.py ARGS` on the CPU, output captured."""
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO), **env_extra)
    env["XLA_FLAGS"] = xla_flags(env_extra.get("XLA_FLAGS", ""))
    return subprocess.Popen([sys.executable, str(REPO / "train.py"), "--config", str(REPO / "configs/tiny.py"),
                             *args], env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def finish(procs: list[subprocess.Popen], timeout: float) -> list[str]:
    """Wait for every process (killing all of them if one hangs); their outputs."""
    outs = []
    try:
        for p in procs:
            outs.append(p.communicate(timeout=timeout)[0])
    except subprocess.TimeoutExpired:
        for q in procs:
            q.kill()
        raise
    return outs


def logged_losses(workdir) -> list[float]:
    return [json.loads(l)["loss"] for l in (pathlib.Path(workdir) / "metrics.jsonl").read_text().splitlines()]


def flat_params(tree) -> dict[str, np.ndarray]:
    import flax

    return {"/".join(k): np.asarray(v) for k, v in flax.traverse_util.flatten_dict(tree).items()}


def restored_params(workdir, step: int):
    from rgbnir_jax.training.checkpointing import read_run_state

    return read_run_state(workdir, step)[1]["params"]


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def check_one_run(c, workdir, history, step):
    """The run logged finite metrics; at checkpoint `step` frozen parameters equal their initial values
    bit for bit and most trainable ones changed; the workdir holds the run's records."""
    import jax

    from rgbnir_jax.training.tasks import make_task

    assert history and all(np.isfinite(r["loss"]) and r["finite"] == 1.0 for r in history)

    before = flat_params(jax.device_get(make_task(c).init_variables()["params"]))
    after = flat_params(restored_params(workdir, step))
    assert before.keys() == after.keys()
    frozen = [p for p in before if any(re.search(f, p) for f in c.frozen)]
    assert bool(frozen) == bool(c.frozen)
    for p in frozen:
        np.testing.assert_array_equal(after[p], before[p], err_msg=p)
    changed = [p for p in before if p not in frozen and not np.array_equal(after[p], before[p])]
    assert len(changed) > 0.5 * (len(before) - len(frozen)), f"only {len(changed)} trainable tensors changed"
    rows = [json.loads(l) for l in (workdir / "metrics.jsonl").read_text().splitlines()]
    assert rows[0]["step"] == 1 and "loss" in rows[0]
    assert (workdir / "loss_curve.png").exists() and (workdir / "config.json").exists()
    assert list((workdir / "tb").iterdir()) and (workdir / "git.txt").read_text().strip()
