"""The trainer end to end on tiny shapes: one step of every config (frozen parameters unchanged, trainable
ones changed), exact resume, a bad key failing before compilation, and device-count invariance."""

import json
import os
import pathlib
import subprocess
import sys

import jax
import numpy as np
import orbax.checkpoint as ocp
import pytest

from rgbnir_jax.training.config import procedural_source
from rgbnir_jax.training.loop import train

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

TINY_MODEL = dict(hidden_dims=(32, 32, 32), n_downsample=3, n_gru_layers=1, corr_levels=2)


@pytest.fixture(scope="module", autouse=True)
def compilation_cache(tmp_path_factory):
    """Share compiled programs between the runs of this module (and its subprocesses)."""
    path = str(tmp_path_factory.mktemp("jax_cache"))
    old = (jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    yield path
    jax.config.update("jax_compilation_cache_dir", old[0])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", old[1])


def tiny_overrides(c, **kw):
    """Shrink any config to CPU-test size (32x32 crops, batch 2, 2 iterations, unrendered procedural data)."""
    c.unlock() if hasattr(c, "unlock") else None
    c.data.train = procedural_source(num_scenes=8, height=40, width=48, seed=0, render=False)
    c.data.mixed = []
    c.data.crop = (32, 32)
    c.data.augment = False
    c.batch_size, c.num_steps, c.train_iters = 2, 1, 2
    c.log_every, c.checkpoint_every, c.progress = 1, 1, False
    for k, v in kw.items():
        c[k] = v
    return c


def load_config(name):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "configs" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.get_config()


def restored_params(workdir, step):
    mngr = ocp.CheckpointManager(pathlib.Path(workdir).absolute() / "checkpoints", item_names=("state", "data"))
    out = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore()))
    mngr.close()
    return out["state"]["params"]


def _flat(tree):
    import flax

    return {"/".join(k): np.asarray(v) for k, v in flax.traverse_util.flatten_dict(tree).items()}


@pytest.mark.parametrize("name", ["tiny", "raft_stereo", "feature_fusion", "image_fusion"])
def test_one_step_of_every_config(name, tmp_path):
    c = load_config(name)
    model = dict(TINY_MODEL, shared_backbone=(name == "tiny"))
    if name == "feature_fusion":
        model.pop("shared_backbone")
    c.model.update(model) if name != "image_fusion" else c.model.update(dict(model, shared_backbone=True))
    tiny_overrides(c)
    if name == "feature_fusion":
        c.loss.lidar_max_points = 64
    history = train(c, tmp_path)
    assert len(history) == 1 and np.isfinite(history[0]["loss"]) and history[0]["finite"] == 1.0
    from rgbnir_jax.training.tasks import make_task

    before = _flat(jax.device_get(make_task(c).init_variables()["params"]))
    after = _flat(restored_params(tmp_path, 1))
    assert before.keys() == after.keys()
    import re

    frozen = [p for p in before if any(re.search(f, p) for f in c.frozen)]
    assert bool(frozen) == bool(c.frozen)
    for p in frozen:
        np.testing.assert_array_equal(after[p], before[p], err_msg=p)
    changed = [p for p in before if p not in frozen and not np.array_equal(after[p], before[p])]
    assert len(changed) > 0.5 * (len(before) - len(frozen)), f"only {len(changed)} trainable tensors changed"
    rows = [json.loads(l) for l in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert rows[0]["step"] == 1 and "loss" in rows[0]
    assert (tmp_path / "loss_curve.png").exists() and (tmp_path / "config.json").exists()
    assert list((tmp_path / "tb").iterdir()) and (tmp_path / "git.txt").read_text().strip()


def tiny_config(**kw):
    c = load_config("tiny")
    tiny_overrides(c, num_steps=4, checkpoint_every=2, **kw)
    c.model.update(dict(TINY_MODEL, shared_backbone=True))
    c.data.shuffle = True
    return c


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    return [r["loss"] for r in train(tiny_config(), tmp_path_factory.mktemp("full"))]


def test_exact_resume(uninterrupted, tmp_path):
    first = train(tiny_config(stop_after_steps=3), tmp_path)  # "killed" after step 3; last checkpoint: 2
    assert [r["step"] for r in first] == [1, 2, 3]
    second = train(tiny_config(), tmp_path)  # the same command again resumes from step 2
    assert [r["step"] for r in second] == [3, 4]
    np.testing.assert_allclose([r["loss"] for r in first], uninterrupted[:3], rtol=1e-6)
    np.testing.assert_allclose([r["loss"] for r in second], uninterrupted[2:], rtol=1e-6)  # step 3 redone
    assert len(set(np.round(uninterrupted, 6))) > 1


def test_bad_key_or_path_fails_before_compiling(tmp_path):
    c = tiny_config()
    c.model.hiden_dims = (8, 8, 8)
    with pytest.raises(KeyError, match="hiden_dims"):
        train(c, tmp_path)
    c = tiny_config()
    c.init_checkpoint = str(tmp_path / "missing.pth")
    with pytest.raises(FileNotFoundError, match="missing.pth"):
        train(c, tmp_path)
    assert not (tmp_path / "metrics.jsonl").exists()


def _run(args, env_extra, cache, timeout=240):
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=cache, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
               JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO), **env_extra)
    return subprocess.Popen([sys.executable, str(REPO / "train.py"), "--config", str(REPO / "configs/tiny.py"),
                             *args], env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


TINY_FLAGS = ["--config.model.hidden_dims=(32,32,32)", "--config.model.n_downsample=3",
              "--config.model.n_gru_layers=1", "--config.model.corr_levels=2", "--config.data.train.num_scenes=8",
              "--config.data.train.height=40", "--config.data.train.width=48", "--config.data.train.render=False",
              "--config.data.crop=(32,32)", "--config.batch_size=2", "--config.train_iters=2",
              "--config.log_every=1", "--config.checkpoint_every=2", "--config.progress=False"]


def _losses(workdir):
    return [json.loads(l)["loss"] for l in (pathlib.Path(workdir) / "metrics.jsonl").read_text().splitlines()]


def test_two_virtual_devices_match_one(uninterrupted, tmp_path, compilation_cache):
    p = _run(TINY_FLAGS + ["--config.num_steps=4", f"--workdir={tmp_path}"],
             {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}, compilation_cache)
    out, _ = p.communicate(timeout=240)
    assert p.returncode == 0, out[-3000:]
    assert "2 device(s)" in out
    np.testing.assert_allclose(_losses(tmp_path), uninterrupted, rtol=2e-5)


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_in_lock_step(uninterrupted, tmp_path, compilation_cache):
    address = f"127.0.0.1:{_free_port()}"
    procs = [_run(TINY_FLAGS + ["--config.num_steps=4", "--config.stop_after_steps=2", f"--workdir={tmp_path}",
                                f"--config.distributed.coordinator_address={address}",
                                "--config.distributed.num_processes=2", f"--config.distributed.process_id={i}"],
                  {"JAX_CPU_COLLECTIVES_IMPLEMENTATION": "gloo"}, compilation_cache) for i in range(2)]
    outs = []
    for p in procs:
        try:
            outs.append(p.communicate(timeout=240)[0])
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            raise
    for p, out in zip(procs, outs):
        assert p.returncode == 0, out[-3000:]
    assert "2 process(es)" in outs[0] and "2 device(s)" in outs[0]
    np.testing.assert_allclose(_losses(tmp_path), uninterrupted[:2], rtol=2e-5)
    assert (tmp_path / "checkpoints" / "2").is_dir()
