"""Train the paper's models: `python train.py --config configs/NAME.py [--config.key=value ...] --workdir DIR`.

Configs: `configs/tiny.py` (a small model on procedural data, minutes on a CPU), `configs/raft_stereo.py`,
`configs/feature_fusion.py`, `configs/image_fusion.py`, and the demo models' `configs/demo_*.py`; each documents
its command.  Running the same command again resumes from the newest intact checkpoint in DIR (and says
which).  One run writes into DIR at a time: a second exits 2 naming the first.  A mistake in the command, a
damaged checkpoint, a full disk, running out of memory or a non-finite loss is one line and exit code 2
(`--debug` shows the traceback); Ctrl-C (exit 130) or SIGTERM (exit 143) says from which checkpoint the same
command resumes.  The logic lives in `rgbnir_jax.training`.
"""

from __future__ import annotations

import difflib
import pathlib
import re
import sys
import warnings

from absl import flags, logging
from ml_collections import config_flags

from rgbnir_jax.cli import one_line, run_command
from rgbnir_jax.cli.compile_cache import FLAG_HELP, setup_command_line
from rgbnir_jax.inference import RandomWeightsWarning
from rgbnir_jax.training.batch_picture import write_batch_picture
from rgbnir_jax.training.config import validate
from rgbnir_jax.training.config_file import load_config
from rgbnir_jax.training.describe import describe_loss, describe_pipeline
from rgbnir_jax.training.loop import train


def _flags(argv: list[str]) -> tuple[flags.FlagValues, dict]:
    """This command's flags, in a set of their own (so that `main` can run again in one process); the config
    overrides are read from `argv`."""
    fv = flags.FlagValues()
    holders = {
        "config": config_flags.DEFINE_config_file("config", None, "path to a config file (configs/NAME.py)",
                                                  flag_values=fv, lock_config=True, sys_argv=argv),
        "workdir": flags.DEFINE_string("workdir", None, "where checkpoints, metrics and plots go", flag_values=fv),
        "stop": flags.DEFINE_integer("stop_after_steps", 0, "end this invocation after N steps (running again "
                                     "resumes)", flag_values=fv),
        "debug": flags.DEFINE_boolean("debug", False, "show tracebacks of errors", flag_values=fv),
        "no_cache": flags.DEFINE_boolean("no-compile-cache", False, FLAG_HELP, flag_values=fv),
        "check": flags.DEFINE_boolean("check", False, "load the config with the overrides, check its keys and "
                                      "values (not its data paths) and exit", flag_values=fv),
        "show_batch": flags.DEFINE_boolean("show-batch", False, "with --check: draw the first training batch "
                                           "into a new PNG in --workdir and print its path", flag_values=fv),
    }
    return fv, holders


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    fv, f = _flags(argv)
    if "--help" in argv or "-h" in argv:
        print(__doc__ + "\nflags:\n" + fv.get_help())
        return 0

    def body() -> int:
        path = _config_arg(argv)  # absl's own message for a missing file is a paragraph
        if path is not None and not pathlib.Path(path.split(":", 1)[0]).is_file():
            raise ValueError(f"--config: {path} is not a file (configs/NAME.py)")
        try:
            rest = fv(argv)
        except flags.Error as error:
            raise ValueError(_clean_flag_error(str(error))) from error
        except (KeyError, AttributeError, IndexError) as error:  # an override of a key the config does not have
            raise ValueError(_unknown_key(argv) or one_line(error)) from error
        if len(rest) > 1:
            raise ValueError(f"unexpected arguments: {rest[1:]}")
        config, workdir = f["config"].value, f["workdir"].value
        if config is None or not workdir:
            raise ValueError("--config and --workdir are required (python train.py --config configs/NAME.py "
                             "--workdir DIR)")
        if f["show_batch"].value and not f["check"].value:
            raise ValueError("--show-batch goes with --check (python train.py --config ... --workdir DIR --check "
                             "--show-batch)")
        resolve_checkpoint_paths(config, check=f["check"].value)
        if f["check"].value:
            validate(config, check_paths=False)
            print(f"config ok: task {config.task}")
            print("pipeline: " + " -> ".join(describe_pipeline(config.data)))
            for line in describe_loss(config):
                print("loss: " + line)
            if f["show_batch"].value:
                print(f"batch picture: {write_batch_picture(config, workdir)}")
            return 0
        logging.set_verbosity(logging.WARNING)  # orbax logs every file it writes at INFO
        # a run from scratch draws random weights on purpose (configs that need a checkpoint refuse to start)
        warnings.filterwarnings("ignore", category=RandomWeightsWarning)
        setup_command_line(not f["no_cache"].value)  # before anything compiles (rgbnir_jax/cli/compile_cache.py)
        train(config, workdir, stop_after_steps=f["stop"].value)
        return 0

    return run_command("train.py", body, debug="--debug" in argv,
                       interrupted=lambda: _resumes(f["workdir"].value if fv.is_parsed() else None),
                       memory_hint=lambda: _memory_hint(f["config"].value))


def _resumes(workdir: str | None) -> str:
    """Where an interrupted run goes on from: the newest checkpoint step in `workdir` (said after
    `train.py: interrupted; ` or `terminated; `)."""
    if not workdir:
        return ""
    folder = pathlib.Path(workdir) / "checkpoints"
    steps = [int(p.name) for p in folder.iterdir() if p.name.isdigit()] if folder.is_dir() else []
    if not steps:
        return f"no checkpoint was saved yet: the same command starts {workdir} over"
    return f"the same command resumes {workdir} from its checkpoint of step {max(steps)}"


ROOT = pathlib.Path(__file__).resolve().parent  # the project: where the configs' relative checkpoint paths point


def _checkpoint_keys(node, prefix: str = ""):
    """(section, key, dotted path) of every non-empty string `*checkpoint` key of a config."""
    for name, value in (node.items() if hasattr(node, "items") else ()):
        if hasattr(value, "items"):
            yield from _checkpoint_keys(value, f"{prefix}{name}.")
        elif name.endswith("checkpoint") and isinstance(value, str) and value:
            yield node, name, prefix + name


def resolve_checkpoint_paths(config, *, check: bool = False) -> None:
    """A relative checkpoint path that is not there from the current folder but is in the project (the demo
    configs' `checkpoints/small/...`) is made absolute, with a note; with `check`, one that is in neither
    place is an error (ValueError naming the key), so `--check` catches what training would fail on."""
    for section, key, path in _checkpoint_keys(config):
        value = pathlib.Path(getattr(section, key))
        if value.exists():
            continue
        if not value.is_absolute() and (ROOT / value).exists():
            setattr(section, key, str(ROOT / value))
            print(f"note: --config.{path}={value} is not in the current folder: using {ROOT / value}",
                  file=sys.stderr)
        elif check:
            raise ValueError(f"--config.{path}: no such checkpoint: {value} (relative to {pathlib.Path.cwd()}); "
                             "pass an existing file or folder")


def _clean_flag_error(text: str) -> str:
    """absl's message for an override of the wrong type, e.g. `--config.batch_size=abc: 'abc' is not an int`."""
    text = re.sub(r"^flag ", "", text.strip())
    return re.sub(r"(?:invalid literal for (\w+)\(\)(?: with base \d+)?|could not convert string to (\w+)): (.+)$",
                  lambda m: f"{m.group(3)} is not a valid {m.group(1) or m.group(2)}", text)


def _config_paths(node, prefix: str = "") -> list[str]:
    """Every key of a config as a dotted path (`optim.learning_rate`, `data.mixed[0].root`), sections too."""
    paths = []
    items = node.items() if hasattr(node, "items") else ()
    for name, value in items:
        path = f"{prefix}{name}"
        paths.append(path)
        if hasattr(value, "items"):
            paths += _config_paths(value, path + ".")
        elif isinstance(value, (list, tuple)):
            for i, item in enumerate(value):
                if hasattr(item, "items"):
                    paths += _config_paths(item, f"{path}[{i}].")
    return paths


def _config_arg(argv: list[str]) -> str | None:
    """The first `--config FILE[:OPTION]` (or `--config=...`) of `argv`."""
    for i, arg in enumerate(argv):
        if arg.startswith("--config="):
            return arg.split("=", 1)[1]
        if arg == "--config" and i + 1 < len(argv):
            return argv[i + 1]
    return None


def _load_config(argv: list[str]):
    """The config file's `get_config()` before overrides, or None when it cannot be had."""
    spec = _config_arg(argv)
    if spec is None:
        return None
    path, _, option = spec.partition(":")
    try:
        return load_config(path, option)
    except Exception:  # noqa: BLE001 -- only for a suggestion; absl reports the real problem
        return None


def _unknown_key(argv: list[str]) -> str | None:
    """'--config.learning_rate: the config has no such key; did you mean --config.optim.learning_rate?' for
    the first override naming no key of the config, with the keys of that name elsewhere (or close to it)."""
    config = _load_config(argv)
    if config is None:
        return None
    paths = _config_paths(config)
    for arg in argv:
        if not arg.startswith("--config."):
            continue
        key = arg[len("--config."):].split("=", 1)[0]
        if key in paths:
            continue
        leaf = key.rsplit(".", 1)[-1]
        found = [p for p in paths if p.rsplit(".", 1)[-1] == leaf]
        found = found or difflib.get_close_matches(key, paths, n=3, cutoff=0.75)
        found = found or [p for p in paths if difflib.get_close_matches(leaf, [p.rsplit(".", 1)[-1]], cutoff=0.8)]
        hint = f"; did you mean {' or '.join('--config.' + p for p in found[:3])}?" if found else (
            "; the keys and their sections are in rgbnir_jax/training/config.py")
        return f"--config.{key}: the config has no such key{hint}"
    return None


def _memory_hint(config) -> str:
    """What needed the memory (the step's batch and crop) and what to lower."""
    size = "" if config is None else (f"a step of batch {config.batch_size} at {tuple(config.data.crop)} crops, "
                                      f"{config.train_iters} iterations; ")
    return (size + "lower --config.batch_size (with --config.accum_steps to keep the batch), "
            "--config.data.crop or --config.train_iters")


if __name__ == "__main__":
    sys.exit(main())
