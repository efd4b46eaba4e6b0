"""Every command the README, data/README.md, acquisition/README.md and the configs' docstrings show in a code
block runs as written, with short settings, in a workspace laid out as a new user's would be.

- Collected: the `python train.py`, `python eval.py`, `python -m ...` and `rgbnir-stereo` lines of fenced and
  indented code blocks (continuations joined, `cmd && cmd` split, comments cut).  Usage synopses (`[--option]`)
  and the test command are left out; commands in running prose are not collected.
- Short settings are appended (`SHORT`, the last value of a flag wins): one training step of a small model
  (the small demo models' architecture, so the documented checkpoints load) in float32, one frame, one
  iteration.  Images are 120 x 160 like the sample's, so the compiled models are shared between commands.
- What a user downloads is stood in for (`DOWNLOADS`): the released `.pth` weights by the committed small
  demo weights (`checkpoints/small/`), SceneFlow (`data/sceneflow`) by crops of the shared SceneFlow sampler, the released real data (`data/real`) by
  the sample, a Middlebury folder by a tiny scene in that format; `DIR` and the images, videos and `/tmp`
  folders the commands name are made in the workspace.  Commands that need the rig's hardware are listed in
  `HARDWARE` and not run.
- The training commands start first, in two processes side by side (`train.main` per command, one
  compilation cache), while the other commands run in this one; `rgbnir_jax.cli.extract` runs after
  them, on their workdirs.
"""

from __future__ import annotations

import ast
import concurrent.futures
import contextlib
import io
import json
import os
import pathlib
import re
import shlex
import shutil
import subprocess
import sys

import cv2
import ml_collections
import numpy as np
import pytest

from conftest import require_shared, xla_flags
from hardware_libs import fail_if_missing, missing_library
from train_helpers import REPO, check_one_run, train_command

DOCS = [REPO / "README.md", REPO / "data" / "README.md", REPO / "acquisition" / "README.md",
        *sorted((REPO / "configs").glob("*.py"))]
COMMAND = re.compile(r"^(python (train\.py|eval\.py|-m \S+)|rgbnir-stereo)\b")
HARDWARE = ("--genicam-cti",)  # needs the rig's cameras and LiDAR
EXTRAS = {"acquisition.drivers.viky": [("harvesters", "harvesters"), ("genicam", "genicam")]}  # the hardware extra

DOWNLOADS = {  # a released file -> its stand-in in the workspace
    "checkpoints/raftstereo-middlebury.pth": "checkpoints/small/raft_stereo.npz",
    "checkpoints/raftstereo-eth3d.pth": "checkpoints/small/raft_stereo.npz",
    "checkpoints/raftstereo-sceneflow.pth": "checkpoints/small/raft_stereo.npz",
    "raftstereo-sceneflow.pth": "checkpoints/small/raft_stereo.npz",
    "checkpoints/model_feature_fusion.pth": "checkpoints/small/feature_fusion.npz",
    "model_image_fusion.pth": "checkpoints/small/image_fusion.npz",
}
TRAIN_SHORT = ["--config.model.hidden_dims=(32,32,32)", "--config.model.n_downsample=3",
               "--config.model.n_gru_layers=1", "--config.model.corr_levels=2", "--config.model.corr_radius=4",
               "--config.data.crop=(40,72)", "--config.batch_size=1", "--config.train_iters=1",
               "--config.log_every=1", "--config.checkpoint_every=1", "--config.progress=False",
               "--stop_after_steps=1"]
SHORT = {  # program -> flags appended
    "train.py": TRAIN_SHORT,
    "eval.py": ["--max-frames", "1", "--iters", "1", "--feature-fusion-iters", "1", "--frames-per-condition", "1",
                "--size", "120", "160", "--no-progress"],
    "rgbnir-stereo": ["--iters", "1"],
    "acquisition render": ["--max-frames", "1", "--renders-per-frame", "1"],
    "acquisition capture": ["--size", "48", "64"],
    "acquisition.drivers.viky": ["--frames", "3"],
    "rgbnir_jax.cli.sample": ["--frames", "4"],
}


def documented_commands() -> list[tuple[str, str]]:
    """(file, command) of every code-block command line (see the module doc)."""
    found = []
    for path in DOCS:
        text = path.read_text().replace("\\\n", " ")
        fenced, in_block, blank = False, False, True
        for raw in text.splitlines():
            if raw.strip().startswith("```"):
                fenced = not fenced
                continue
            in_block = raw.startswith("    ") and (blank or in_block)  # an indented block starts after a blank
            blank = not raw.strip()
            if path.suffix == ".md" and not (fenced or in_block) or path.suffix == ".py" and not raw.startswith("    "):
                continue
            for part in raw.split("  #")[0].split("&&"):
                line = " ".join(part.split())
                if COMMAND.match(line) and "[--" not in line and "pytest" not in line:
                    found.append((str(path.relative_to(REPO)), line))
    return found


COMMANDS = documented_commands()


def _program(argv: list[str]) -> str:
    if argv[0] == "rgbnir-stereo":
        return "rgbnir-stereo"
    if argv[1] == "-m":
        return argv[2] + (f" {argv[3]}" if argv[2] == "acquisition" and len(argv) > 3 else "")
    return argv[1]


ORDER = ["rgbnir_jax.cli.sample", "acquisition render", "acquisition capture", "acquisition.drivers.viky",
         "acquisition verify", "acquisition recover", "eval.py", "rgbnir-stereo", "train.py",
         "rgbnir_jax.cli.extract"]


def _prepared(command: str, ws: pathlib.Path) -> list[str]:
    """argv of `command` with the stand-ins, the workspace's /tmp and the short settings."""
    for released, stand_in in DOWNLOADS.items():
        command = re.sub(rf"(?<![\w/.-]){re.escape(released)}\b", stand_in, command)
    command = command.replace("--sceneflow DIR --out DIR", "--sceneflow data/sceneflow --out out/rendered")
    command = command.replace("DIR", "out/DIR")
    command = command.replace("/tmp/", f"{ws}/tmp/")
    argv = shlex.split(command)
    program = _program(argv)
    short = list(SHORT.get(program, []))
    if program == "train.py":
        short.append("--config.compute_dtype=float32")  # the recipes' bfloat16 steps compile 2-3x longer
    return argv + short


ALL = sorted(((where, c) for where, c in COMMANDS if not any(h in c for h in HARDWARE)),
             key=lambda wc: ORDER.index(_program(shlex.split(wc[1]))))


def test_the_docs_document_commands():
    programs = {_program(shlex.split(c)) for _, c in COMMANDS}
    assert len(COMMANDS) >= 25 and set(ORDER) - {"acquisition recover"} <= programs, programs
    assert any(h in c for _, c in COMMANDS for h in HARDWARE)


def _images(ws: pathlib.Path) -> None:
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.integers(0, 256, (120, 168, 3)).astype(np.uint8), (3, 3), 0)
    left, right = base[:, :160], base[:, 4:164]
    for i in range(2):
        for side, image in (("left", left), ("right", right)):
            (ws / side).mkdir(exist_ok=True)
            cv2.imwrite(str(ws / side / f"{i:03d}.png"), image)
    for name, image in (("L", left), ("R", right), ("NL", left[..., 1]), ("NR", right[..., 1])):
        cv2.imwrite(str(ws / f"{name}.png"), image)
    for side, image in (("left", left), ("right", right)):
        video = cv2.VideoWriter(str(ws / f"{side}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 5, (160, 120))
        for _ in range(2):
            video.write(image)
        video.release()


def _sceneflow(sampler: pathlib.Path, out: pathlib.Path) -> None:
    """The SceneFlow sampler's frames, 96 x 128 crops of them (the same files and formats, a quicker render)."""
    from rgbnir_jax.data import read_pfm, read_png, write_pfm, write_png

    rows, cols = slice(150, 246), slice(400, 528)
    for path in sampler.rglob("*"):
        target = out / path.relative_to(sampler)
        if path.suffix == ".png":
            write_png(target, read_png(path)[rows, cols])
        elif path.suffix == ".pfm":
            target.parent.mkdir(parents=True, exist_ok=True)
            write_pfm(target, read_pfm(path)[rows, cols])
        elif path.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, target)


def _middlebury(ws: pathlib.Path) -> None:
    from test_eval_benchmarks import _middlebury_folder

    built = _middlebury_folder(ws / "tmp" / "mb")
    target = ws / "data" / "middlebury" / "MiddEval3"
    target.parent.mkdir(parents=True)
    shutil.move(str(built / "MiddEval3"), target)


def _env(cache: pathlib.Path) -> dict:
    return dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO), JAX_COMPILATION_CACHE_DIR=str(cache),
                JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", XLA_FLAGS=xla_flags())


def _launch(argv: list[str], ws: pathlib.Path, cache: pathlib.Path, stdin: str | None = None):
    return subprocess.run([sys.executable, *argv[1:]], cwd=ws, env=_env(cache), input=stdin, capture_output=True,
                          text=True, timeout=600)


# Runs `train.main(argv)` for each JSON argv line of stdin in one process (train.py's flags are its own per
# call), printing {"rc", "out"} per command: the imports are paid once.
TRAIN_RUNNER = """
import contextlib, io, json, sys
sys.path.insert(0, ".")
import train
for line in sys.stdin:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            rc = train.main(json.loads(line))
        except BaseException as error:  # noqa: BLE001 -- reported to the test
            rc, _ = 99, print(repr(error), file=out)
    print(json.dumps({"rc": rc, "out": out.getvalue()[-4000:]}), flush=True)
"""


def _train_in_one_process(commands: list[list[str]], ws: pathlib.Path, cache: pathlib.Path) -> list[tuple]:
    proc = subprocess.run([sys.executable, "-c", TRAIN_RUNNER], cwd=ws, env=_env(cache), capture_output=True,
                          text=True, timeout=900, input="".join(json.dumps(c[1:]) + "\n" for c in commands))
    results = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    results += [{"rc": proc.returncode or 98, "out": proc.stderr[-4000:]}] * (len(commands) - len(results))
    return [(r["rc"], r["out"]) for r in results]


def _in_process(argv: list[str]) -> tuple[int, str]:
    """Run a `python -m` / `rgbnir-stereo` / `eval.py` command's main() here; (exit code, output)."""
    import importlib.util

    program = _program(argv)
    if program == "rgbnir-stereo":
        module, args = "rgbnir_jax.predict.__main__", argv[1:]
    elif program == "eval.py":
        module, args = "rgbnir_jax.cli.evaluate", argv[2:]
    else:
        module, args = argv[2], argv[3:]
        if importlib.util.find_spec(module).submodule_search_locations:  # a package: its __main__
            module += ".__main__"
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            rc = importlib.import_module(module).main(args)
        except SystemExit as exit_:
            rc = exit_.code
    return int(rc or 0), out.getvalue()


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """The workspace, with the sample and the rendered data made by their documented commands, and the
    training commands started (futures)."""
    ws = tmp_path_factory.mktemp("user")
    for name in ("train.py", "eval.py", "configs"):
        (ws / name).symlink_to(REPO / name)
    for weights in ("demo", "small"):
        shutil.copytree(REPO / "checkpoints" / weights, ws / "checkpoints" / weights)
    (ws / "data").mkdir()
    _sceneflow(require_shared("data/sceneflow_sampler"), ws / "data" / "sceneflow")
    (ws / "data" / "real").symlink_to(ws / "data" / "sample")
    (ws / "tmp").mkdir()
    _images(ws)
    _middlebury(ws)
    done: dict[str, tuple[int, str]] = {}
    old = os.getcwd()
    os.chdir(ws)
    try:
        for _, command in ALL:
            if _program(shlex.split(command)) in ("rgbnir_jax.cli.sample", "acquisition render"):
                done[command] = _in_process(_prepared(command, ws))
    finally:
        os.chdir(old)
    cache = tmp_path_factory.mktemp("jax_cache")
    commands = [c for _, c in ALL if c.startswith("python train")]
    halves = [commands[0::2], commands[1::2]]  # two processes, side by side with this one's commands
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=2)
    futures = [pool.submit(_train_in_one_process, [_prepared(c, ws) for c in half], ws, cache) for half in halves]
    trains = {c: (future, i) for half, future in zip(halves, futures) for i, c in enumerate(half)}
    yield ws, done, trains
    pool.shutdown(wait=True, cancel_futures=True)


@pytest.mark.parametrize("where, command", ALL, ids=[f"{w}: {c[:70]}" for w, c in ALL])
def test_documented_command_runs(where, command, workspace, monkeypatch):
    ws, done, trains = workspace
    argv = _prepared(command, ws)
    program = _program(argv)
    fail_if_missing([missing_library(module, package) for module, package in EXTRAS.get(program, [])])
    if command in done:
        rc, out = done[command]
    elif command in trains:
        future, i = trains[command]
        rc, out = future.result()[i]
    elif program == "rgbnir_jax.cli.extract":
        for future, _ in trains.values():
            future.result()
        monkeypatch.chdir(ws)
        rc, out = _in_process(argv)
    elif program == "acquisition capture" and "--interactive" in argv:
        proc = _launch(argv, ws, ws / "tmp" / "cache", stdin="q")  # a pipe: keys are read from it; q quits
        rc, out = proc.returncode, proc.stdout + proc.stderr
    else:
        monkeypatch.chdir(ws)
        rc, out = _in_process(argv)
    assert rc == 0, f"{where}: {' '.join(argv)}\n{out[-3000:]}"
    if program == "train.py":  # one step: frozen parameters kept bit for bit, most trainable ones moved
        workdir = ws / argv[argv.index("--workdir") + 1]
        config = ml_collections.ConfigDict(json.loads((workdir / "config.json").read_text()))
        history = [json.loads(line) for line in (workdir / "metrics.jsonl").read_text().splitlines()]
        monkeypatch.chdir(ws)  # the config's checkpoint paths are the command's, relative to the workspace
        check_one_run(config, workdir, history, 1)
    if program == "eval.py":
        out_dir = argv[argv.index("--out") + 1] if "--out" in argv else "out/eval"
        assert (ws / out_dir / "results.json").exists()


MISTAKES = [  # a user's mistake on each command line -> the one line that names it
    (["python", "eval.py", "--data", "no/such/folder"], "does not exist"),
    (["rgbnir-stereo", "--left", "missing.png", "--right", "missing.png"], "missing.png"),
    (["python", "-m", "acquisition", "verify", "."], "no frames"),
    (["python", "-m", "acquisition", "render", "--sceneflow", "no/such", "--out", "o"], "no/such"),
    (["python", "-m", "acquisition", "capture", "--simulate", "--frames", "-1", "--out", "o"], "--frames"),
    (["python", "-m", "rgbnir_jax.cli.sample", "--frames", "0"], "--frames must be at least 1"),
    (["python", "-m", "rgbnir_jax.cli.extract", "no/such", "o.npz"], "no config.json"),
    (["python", "-m", "benchmarks", "--areas", "trainig"], "unknown area 'trainig'"),
]


@pytest.mark.parametrize("argv, names", MISTAKES, ids=[" ".join(a[:4]) for a, _ in MISTAKES])
def test_a_mistake_is_one_line_and_exit_2(argv, names, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out = _in_process(argv)
    lines = [line for line in out.splitlines() if line.strip() and not line.startswith("usage:")
             and not line.startswith(" ")]
    assert rc == 2 and "Traceback" not in out and names in out, out
    assert len([line for line in lines if "error" in line]) == 1, out


@pytest.mark.parametrize("old, new", [("rgbnir_jax.training.extract", "rgbnir_jax.cli.extract"),
                                      ("rgbnir_jax.data.sample", "rgbnir_jax.cli.sample")])
def test_a_command_that_moved_to_the_command_line_package_says_where(old, new, tmp_path):
    run = subprocess.run([sys.executable, "-m", old, "--out", "o"], cwd=tmp_path, capture_output=True, text=True,
                         env=dict(os.environ, JAX_PLATFORMS="cpu"), timeout=120)
    assert (run.returncode, run.stdout, run.stderr) == (2, "", f"python -m {old} is now python -m {new}\n")
    assert not any(tmp_path.iterdir())  # nothing written


TRAIN_MISTAKES = [  # train.py's
    (["--config", "configs/nope.py", "--workdir", "w"], "--config: configs/nope.py is not a file"),
    (["--config", "configs/tiny.py", "--workdir", "w", "--config.num_stepz=3"], "did you mean --config.num_steps?"),
    (["--config", "configs/tiny.py", "--workdir", "w", "--config.batch_size=-1"], "batch_size"),
    (["--config", "configs/tiny.py", "--workdir", "w", "--config.learning_rate=1e-3"],  # one level off
     "--config.learning_rate: the config has no such key; did you mean --config.optim.learning_rate?"),
    (["--config", "configs/tiny.py", "--workdir", "w", "--config.batch_size=abc"],
     "--config.batch_size=abc: 'abc' is not a valid int"),
    (["--config", "configs/raft_stereo.py", "--workdir", "w", "--config.data.train.root=no/such"], "no/such"),
    (["--config", "configs/tiny.py"], "--workdir are required"),
]


def test_train_mistakes_are_one_line_and_exit_2(capsys):
    train = train_command()
    for args, names in TRAIN_MISTAKES:
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(REPO)
            rc = train.main(["train.py", *args])
        err = capsys.readouterr().err
        assert rc == 2 and "Traceback" not in err and names in err, err
        assert len(err.strip().splitlines()) == 1, err


def test_a_demo_config_run_from_another_folder_finds_its_checkpoint(tmp_path, capsys, monkeypatch):
    """The demo configs' `checkpoints/small/...` is the project's; a missing checkpoint fails `--check`."""
    train = train_command()
    monkeypatch.chdir(tmp_path)
    config = str(REPO / "configs" / "demo_feature_fusion.py")
    assert train.main(["train.py", "--config", config, "--workdir", "w", "--check"]) == 0
    err = capsys.readouterr().err
    assert f"using {REPO / 'checkpoints' / 'small' / 'raft_stereo.npz'}" in err, err
    assert train.main(["train.py", "--config", config, "--workdir", "w", "--check",
                       "--config.init_checkpoint=no/such.npz"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"train.py: error: --config.init_checkpoint: no such checkpoint: no/such.npz (relative to "
                   f"{tmp_path}); pass an existing file or folder"], err


def test_the_configs_docstrings_keep_their_line_continuations_and_the_readmes_paths():
    """`help(config)` shows the commands as written (a raw docstring keeps each `\\`), and the commands use the
    paths the README and the code use: `checkpoints/` for released weights, `out/` for workdirs."""
    for path in sorted((REPO / "configs").glob("*.py")):
        source = path.read_text()
        written = source[:source.index('"""', source.index('"""') + 3)]
        doc = ast.get_docstring(ast.parse(source), clean=False)  # what `help(config)` shows
        assert doc.count("\\\n") == written.count("\\\n"), path.name
        commands = [c for where, c in COMMANDS if where == f"configs/{path.name}"]
        for command in commands:
            assert "--workdir runs/" not in command, (path.name, command)
            assert not re.search(r"=(raftstereo|model_)[\w-]*\.pth", command), (path.name, command)
