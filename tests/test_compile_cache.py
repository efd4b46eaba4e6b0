"""The command lines' persistent compilation cache (`rgbnir_jax/cli/compile_cache.py`): where it lives, how it
is turned off, and a command run twice in a temporary `XDG_CACHE_HOME` that loads its programs the second time.

The rest of the suite runs with the cache off (`RGBNIR_COMPILE_CACHE=0`, `conftest.py`)."""

from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import subprocess
import sys
import time
import warnings

import jax
import numpy as np
import pytest

import rgbnir_jax
from conftest import xla_flags
from rgbnir_jax.cli import compile_cache
from rgbnir_jax.data import write_png

REPO = pathlib.Path(__file__).resolve().parents[1]
TINY = rgbnir_jax.RAFTStereoConfig(hidden_dims=(16, 16, 16), n_downsample=3, n_gru_layers=1, corr_levels=2,
                                   corr_radius=2, shared_backbone=True, valid_iters=2)

# `rgbnir-stereo ARGS` in a process that counts its compilations (JAX's monitoring events) and prints them.
RUNNER = """
import json, sys
import jax.monitoring
seen = {"compile_s": 0.0, "hits": 0, "misses": 0, "executables": 0}
def on_duration(event, seconds, **kwargs):
    if event == "/jax/core/compile/backend_compile_duration":
        seen["compile_s"] += seconds
def on_event(event, **kwargs):
    if event.startswith("/jax/compilation_cache/cache_"):
        seen[event.rsplit("_", 1)[1]] += 1
    if event == "/rgbnir_jax/program_store/executable_loaded":
        seen["executables"] += 1
jax.monitoring.register_event_duration_secs_listener(on_duration)
jax.monitoring.register_event_listener(on_event)
from rgbnir_jax.predict.__main__ import main
rc = main(sys.argv[1:])
print("COUNTS " + json.dumps(seen))
sys.exit(rc)
"""


def test_the_folder_follows_xdg_cache_home(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compile_cache.cache_dir() == tmp_path / "rgbnir-jax" / "xla"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert compile_cache.cache_dir() == tmp_path / "home" / ".cache" / "rgbnir-jax" / "xla"


def test_off_by_flag_or_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compile_cache.enable_compile_cache(False) is None
    for off in ("0", "false", "off"):
        monkeypatch.setenv(compile_cache.CACHE_ENV, off)
        assert compile_cache.enable_compile_cache(True) is None
    assert not (tmp_path / "rgbnir-jax").exists()
    assert jax.config.jax_compilation_cache_dir != str(compile_cache.cache_dir())


def test_every_command_line_has_the_flag():
    from rgbnir_jax.evaluation.cli import build_parser as eval_parser
    from rgbnir_jax.predict.__main__ import build_parser as predict_parser

    assert eval_parser().parse_args(["--no-compile-cache"]).no_compile_cache
    assert predict_parser().parse_args(["--left", "l", "--right", "r", "--no-compile-cache"]).no_compile_cache
    spec = importlib.util.spec_from_file_location("train_cli", REPO / "train.py")
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    fv, holders = train._flags(["train.py"])
    fv(["train.py", "--no-compile-cache"])
    assert holders["no_cache"].value


def test_announce_compile_names_the_work(capsys):
    with compile_cache.announce_compile("a tiny program"):
        jax.jit(lambda x: x * 2 + 1)(np.arange(3.0)).block_until_ready()
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "compiling a tiny program ..." and err[-1].startswith("compiled in ")


@pytest.mark.parametrize("events, said", [
    (("/jax/compilation_cache/cache_hits",), "loaded from the compilation cache in "),
    (("/rgbnir_jax/program_store/executable_loaded",), "loaded from the program store in "),
    (("/rgbnir_jax/program_store/executable_loaded", "/jax/compilation_cache/cache_misses"), "compiled in "),
    ((), "compiled in ")])
def test_announce_compile_says_where_the_program_came_from(capsys, events, said):
    with compile_cache.announce_compile("the train step"):
        for event in events:
            jax.monitoring.record_event(event)
    assert capsys.readouterr().err.splitlines()[-1].startswith(said)


def test_a_slow_compilation_says_so_while_it_runs(capsys):
    announcer = compile_cache._Announcer(0.05, when=lambda: True)
    event = "/jax/core/compile/backend_compile_duration"
    announcer.on_scalar(event, 0.0, fun_name="jit(slow)")
    time.sleep(0.5)
    assert capsys.readouterr().err == "compiling jit(slow) ...\n"  # said while it compiles
    announcer.on_duration(event, 2.5, fun_name="jit(slow)")
    announcer.on_scalar(event, 0.0, fun_name="jit(fast)")
    announcer.on_duration(event, 0.01, fun_name="jit(fast)")  # done before after_s: nothing said
    time.sleep(0.2)
    assert capsys.readouterr().err == "compiled jit(slow) in 2.5 s\n"
    quiet = compile_cache._Announcer(0.0, when=lambda: False)  # stderr not a terminal
    quiet.on_scalar(event, 0.0, fun_name="jit(slow)")
    time.sleep(0.2)
    quiet.on_duration(event, 2.5, fun_name="jit(slow)")
    assert capsys.readouterr().err == ""


def test_an_open_progress_bar_says_compiling_on_any_stderr():
    """Not only on a terminal: a bar in a log (here a StringIO) says what it waits for, then goes back."""
    import io

    from tqdm import tqdm

    log = io.StringIO()
    with tqdm(total=3, desc="train", file=log) as bar:
        with compile_cache.announce_compile("the train step"):
            assert bar.desc == "train (compiling the train step)"
        assert bar.desc == "train"
        announcer = compile_cache._Announcer(0.05, when=lambda: False)  # stderr not a terminal
        event = "/jax/core/compile/backend_compile_duration"
        announcer.on_scalar(event, 0.0, fun_name="jit(slow)")
        time.sleep(0.5)
        assert bar.desc == "train (compiling jit(slow))"
        announcer.on_duration(event, 2.5, fun_name="jit(slow)")
        assert bar.desc == "train"
    assert "train (compiling the train step)" in log.getvalue() and "(compiling jit(slow))" in log.getvalue()


def _run(args: list[str], env: dict, cwd: pathlib.Path) -> dict:
    proc = subprocess.run([sys.executable, "-c", RUNNER, *args], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    line = next(line for line in proc.stdout.splitlines() if line.startswith("COUNTS "))
    return json.loads(line[len("COUNTS "):])


def test_a_second_run_loads_its_programs_from_the_cache(tmp_path):
    weights = tmp_path / "tiny.npz"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # random weights on purpose
        rgbnir_jax.load_stereo_model(None, TINY).save(weights)
    left = np.random.default_rng(0).integers(0, 256, (40, 64, 3), dtype=np.uint8)
    write_png(tmp_path / "left.png", left)
    write_png(tmp_path / "right.png", np.roll(left, -4, axis=1))
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env.update(XDG_CACHE_HOME=str(tmp_path / "cache"), PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu",
               XLA_FLAGS=xla_flags())
    env[compile_cache.CACHE_ENV] = "1"
    folder = tmp_path / "cache" / "rgbnir-jax" / "xla"
    outputs = []
    runs = []
    for run in ("first", "second"):
        out = tmp_path / run
        runs.append(_run(["--left", "left.png", "--right", "right.png", "--model", str(weights), "--iters", "2",
                          "--out", str(out)], env, tmp_path))
        outputs.append(np.load(out / "left.npy"))
        programs = sorted(p.name for p in (folder.parent / "programs").iterdir())
        if run == "first":
            entries = sorted(p.name for p in folder.iterdir())
            assert entries, "the first run wrote nothing into the cache"
            stored = programs
            assert any(name.startswith("make_disparity_fn") and name.endswith(".jaxprog") for name in stored)
            assert any(name.startswith("make_disparity_fn") and name.endswith(".jaxexe") for name in stored)
        else:
            assert programs == stored  # the second run exported nothing new: it called the stored programs
            # (it may still add a compiled program: one that compiled under MIN_COMPILE_TIME_S the first time)
            before_off = sorted(p.name for p in folder.iterdir())
    first, second = runs
    assert first["misses"] > 0 and first["hits"] == 0 and first["executables"] == 0, first
    # the second run loads the stereo program's executable from the program store (so the compilation cache is
    # not asked for it), and needs fewer programs: the store keeps the model's parameter shapes, so it never
    # initialises one; programs compiled faster than MIN_COMPILE_TIME_S are not kept, and which those are
    # depends on the machine's load
    assert second["executables"] >= 1, (entries, second)
    assert second["compile_s"] < first["compile_s"] / 2, (first, second)
    np.testing.assert_array_equal(outputs[0], outputs[1])  # the cached program computes the same

    # turned off: nothing read or written
    off = _run(["--left", "left.png", "--right", "right.png", "--model", str(weights), "--iters", "2",
                "--out", str(tmp_path / "off"), "--no-compile-cache"], env, tmp_path)
    assert off["hits"] == off["misses"] == off["executables"] == 0, off
    assert sorted(p.name for p in folder.iterdir()) == before_off
