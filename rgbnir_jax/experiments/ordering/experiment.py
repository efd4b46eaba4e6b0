"""`python -m rgbnir_jax.experiments.ordering [--out out/ordering] [--publish]`: the paper's result in miniature.

Trains (or resumes) the three demo models on the project's own renders (`configs/ordering_*.py`), in order (the
image fusion runs through the trained RAFT-Stereo, the feature fusion starts from it), evaluates them beside SGBM
on the default `ProceduralSequence()` and on the sequences of `OTHER_SEEDS`, checks the paper's claims
(`report.claims`) on each, and with `--real DIR` scores RAFT-Stereo on RGB against SGBM on real RGB pairs.
Files under `--out` (one writer at a time):
- `ordering.json`: the resolved training configs and the evaluation's settings; a rerun with other settings is
  refused naming what differs, unless `--fresh` (removes what this command wrote) or `--retrain MODEL ...`
  names the models whose configs changed (their runs, those trained from them and the evaluation are redone).
- `<model>/`: the training run (`train.py`'s workdir); `weights/<model>.npz`: its weights (float16).
- `eval/`, `eval-seed<N>/`, `eval-real/`: the evaluations (they resume too); `table.md`, `table.json`,
  `ordering.png`: the results and claims.
`--publish` copies the weights to `checkpoints/demo/` with `check.json` (`report.demo_check`).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys

from rgbnir_jax.cli import run_command
from rgbnir_jax.data import open_dataset
from rgbnir_jax.evaluation.checkpoints import load_models
from rgbnir_jax.evaluation.methods import MethodRunner, select_methods
from rgbnir_jax.evaluation.report import aggregate
from rgbnir_jax.evaluation.runner import evaluate
from rgbnir_jax.evaluation.sequence import DEFAULT_SIZE, ProceduralSequence
from rgbnir_jax.experiments.recorded import config_settings, differences
from rgbnir_jax.experiments.ordering.report import (REAL_METHODS, claims, demo_check, real_pairs_claim,
                                                    write_figure, write_table)
from rgbnir_jax.files.atomic import write_atomically
from rgbnir_jax.files.folder_lock import hold_folder
from rgbnir_jax.inference import DEMO_WEIGHTS
from rgbnir_jax.training.config_file import load_config
from rgbnir_jax.training.extract import extract
from rgbnir_jax.training.loop import train

PROG = "python -m rgbnir_jax.experiments.ordering"
REPO = pathlib.Path(__file__).resolve().parents[3]
MODELS = ("raft_stereo", "image_fusion", "feature_fusion")  # in training order
CONFIGS = {m: REPO / "configs" / f"ordering_{m}.py" for m in MODELS}
DEPENDS_ON = {"image_fusion": ("raft_stereo",), "feature_fusion": ("raft_stereo",)}  # runs through / starts from
EVAL_KEYS = {"raft_stereo": "raft", "image_fusion": "image_fusion", "feature_fusion": "feature_fusion"}
METHODS = ("raft-rgb", "raft-learned", "feature-fusion", "sgbm-rgb", "sgbm-nir", "sgbm-channel-sum", "sgbm-learned")
STATE_FILE = "ordering.json"
OTHER_SEEDS = (11, 12, 13)  # further sequences of the generator: other scenes, the same lightings and size
QUICK_SEEDS = (1,)
DEMO_CHECK = DEMO_WEIGHTS["raft_stereo"].parent / "check.json"  # the numbers tests/test_demo_weights.py recomputes


def evaluations(out: pathlib.Path) -> list[str]:
    """The folders of this command's evaluations under `out` that exist (only names it writes)."""
    names = ["eval", "eval-real", *(f"eval-seed{seed}" for seed in (*OTHER_SEEDS, *QUICK_SEEDS))]
    return [name for name in names if (out / name).is_dir()]


def model_configs(out: pathlib.Path, *, quick: bool = False, progress: bool = True) -> dict:
    """The three training configs: configs/ordering_*.py with the image fusion's frozen RAFT-Stereo and the feature
    fusion's start set to this run's RAFT-Stereo weights (`out/weights/raft_stereo.npz`).  `quick`: a smoke test
    (2 steps, batch 1, 64 x 96 crops of 8 scenes of 96 x 128, no SceneFlow frames)."""
    raft_weights = str(out / "weights" / "raft_stereo.npz")
    configs = {}
    for model in MODELS:
        c = load_config(CONFIGS[model])
        if model == "image_fusion":
            c.image_fusion.stereo_checkpoint = raft_weights
        if model == "feature_fusion":
            c.init_checkpoint = raft_weights
        if quick:
            c.num_steps, c.batch_size, c.train_iters, c.checkpoint_every, c.log_every = 2, 1, 2, 2, 1
            c.data.train.update(num_scenes=8, height=96, width=128)
            c.data.mixed, c.data.crop = [], (64, 96)
        c.progress = progress
        configs[model] = c
    return configs


def eval_settings(quick: bool = False) -> dict:
    """The evaluation: the default sequence (4 scenes per condition, 240 x 320, seed 0, the rig's geometry), each
    model at its own inference iterations; `quick`: 1 scene per condition at 96 x 128."""
    return {"frames_per_condition": 1 if quick else 4, "size": [96, 128] if quick else None, "seed": 0,
            "methods": list(METHODS)}


def with_dependents(models) -> list[str]:
    """`models` and the models trained from them (`DEPENDS_ON`), in training order; ValueError for an unknown name."""
    unknown = sorted(set(models) - set(MODELS))
    if unknown:
        raise ValueError(f"--retrain: unknown model {unknown[0]!r}; the models are {', '.join(MODELS)}")
    chosen = set(models)
    for model in MODELS:  # training order: a model's inputs come before it
        if chosen & set(DEPENDS_ON.get(model, ())):
            chosen.add(model)
    return [m for m in MODELS if m in chosen]


def prepare_out(out: pathlib.Path, state: dict, fresh: bool, retrain=()) -> list[str]:
    """Record `state` in `out/ordering.json`; an earlier record with other settings is refused unless `fresh` or
    each model whose settings differ is in `retrain` or trained from one that is (their runs and the evaluation
    are removed, to be redone).  Returns the models removed."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / STATE_FILE
    if fresh:
        for name in (*MODELS, "weights", *evaluations(out)):
            shutil.rmtree(out / name, ignore_errors=True)
        for name in (STATE_FILE, "table.md", "table.json", "ordering.png"):
            (out / name).unlink(missing_ok=True)
    allowed, removed = with_dependents(retrain), []
    if path.exists():
        old, new = json.loads(path.read_text()), state
        changed = [m for m in MODELS
                   if differences(old.get("models", {}).get(m), new.get("models", {}).get(m))]
        for model in MODELS:  # training order: a removed model's dependents go with it
            if model in allowed and (model in changed or set(DEPENDS_ON.get(model, ())) & set(removed)):
                removed.append(model)
        kept = lambda record: {"models": {m: v for m, v in record.get("models", {}).items() if m not in removed},
                               "eval": record.get("eval")}
        diffs = differences(kept(old), kept(new))
        if diffs:
            shown = "; ".join(diffs[:3]) + (f"; and {len(diffs) - 3} more" if len(diffs) > 3 else "")
            todo = [m for m in changed if m not in removed]
            hint = f"--retrain {' '.join(todo)} to train {'it' if len(todo) == 1 else 'them'} again, " \
                if todo and not differences(old.get("eval"), new.get("eval")) else ""
            raise ValueError(f"out: {out} holds a run made with other settings ({shown}); pass {hint}--fresh to "
                             "start over, or another --out")
        for model in removed:  # written by this command: rebuilt by the rerun
            print(f"{model}: removing its earlier run in {out / model} (--retrain)", file=sys.stderr)
            shutil.rmtree(out / model, ignore_errors=True)
            (out / "weights" / f"{model}.npz").unlink(missing_ok=True)
        for name in evaluations(out) if removed else ():  # scored with the old weights
            shutil.rmtree(out / name, ignore_errors=True)
    write_atomically(path, json.dumps(state, indent=1))
    return removed


def train_model(out: pathlib.Path, model: str, config) -> pathlib.Path:
    """Train (or resume) `model` in `out/<model>` to its last step; returns its weights, `out/weights/<model>.npz`."""
    work = out / model
    if not (work / "checkpoints" / str(config.num_steps)).is_dir():  # the final checkpoint: training is done
        print(f"{model}: training in {work} ({config.num_steps} steps; rerun to resume)", file=sys.stderr)
        train(config, work)
    (out / "weights").mkdir(exist_ok=True)
    return extract(work, out / "weights" / f"{model}.npz", half=True, overwrite=True)


def evaluate_models(out: pathlib.Path, models: dict, dataset, methods, folder: str, *, identity: str,
                    progress: bool) -> tuple[list, dict]:
    """Evaluate `models` (`load_models`'s) and SGBM with `methods` on `dataset` into `out/folder`; returns the
    per-frame records and `aggregate`'s table."""
    records = evaluate(dataset, MethodRunner(models), select_methods(methods), out / folder, identity=identity,
                       progress=progress, say=lambda line: print(line, file=sys.stderr))
    return records, aggregate(records)


def sequence_of(settings: dict, seed: int) -> ProceduralSequence:
    """The evaluation sequence of `settings` drawn from `seed`."""
    size = {"size": tuple(settings["size"])} if settings["size"] else {}
    return ProceduralSequence(settings["frames_per_condition"], seed=seed, **size)


def run(out, *, quick: bool = False, fresh: bool = False, retrain=(), publish: bool = False, real=None,
        progress: bool = True) -> dict:
    """Run the experiment into `out` (module doc); returns the default sequence's claims (`report.claims`) with
    `sequences` (each other seed's) and `real` (`report.real_pairs_claim` on the RGB benchmark folder `real`,
    or None)."""
    if publish and quick:
        raise ValueError("--publish: a --quick run's weights are a smoke test, not demo weights")
    out = pathlib.Path(out)
    configs = model_configs(out, quick=quick, progress=progress)
    settings = eval_settings(quick)
    with hold_folder(out, "ordering"):
        prepare_out(out, {"models": {m: config_settings(c) for m, c in configs.items()}, "eval": settings}, fresh,
                    retrain)
        weights = {m: train_model(out, m, configs[m]) for m in MODELS}
        models, _ = load_models({EVAL_KEYS[m]: p for m, p in weights.items()}, set(EVAL_KEYS.values()))
        default = sequence_of(settings, settings["seed"])
        records, results = evaluate_models(out, models, default, settings["methods"], "eval",
                                           identity=default.describe(), progress=progress)
        checked = claims(results)
        sequences = {}
        for seed in (QUICK_SEEDS if quick else OTHER_SEEDS):
            sequence = sequence_of(settings, seed)
            other = evaluate_models(out, models, sequence, settings["methods"], f"eval-seed{seed}",
                                    identity=sequence.describe(), progress=progress)[1]
            sequences[f"seed {seed}"] = (other, claims(other))
        real_pairs = None
        if real is not None:
            bench = evaluate_models(out, models, open_dataset(real), REAL_METHODS, "eval-real",
                                    identity=f"data {pathlib.Path(real).resolve()}", progress=progress)[1]
            real_pairs = (bench, real_pairs_claim(bench))
        print(write_table(out, results, checked, configs, sequences=sequences, real=real_pairs))
        write_figure(out, results, {m: out / m / "metrics.jsonl" for m in MODELS})
    if publish:
        for model, path in weights.items():
            shutil.copyfile(path, DEMO_WEIGHTS[model])
            print(f"published {path} -> {DEMO_WEIGHTS[model]}", file=sys.stderr)
        sequence = {"frames_per_condition": settings["frames_per_condition"],
                    "size": settings["size"] or list(DEFAULT_SIZE), "seed": settings["seed"]}
        check = demo_check(records, results, sequence, made_by=f"{PROG} --publish")
        DEMO_CHECK.write_text(json.dumps(check, indent=1) + "\n")
    return {**checked, "sequences": {n: c for n, (_, c) in sequences.items()},
            "real": None if real_pairs is None else real_pairs[1]}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="out/ordering", help="output folder (default %(default)s)")
    p.add_argument("--publish", action="store_true", help="copy the trained weights to checkpoints/demo/ afterwards")
    p.add_argument("--quick", action="store_true", help="a smoke test: 2 steps per model, 96 x 128 frames")
    p.add_argument("--fresh", action="store_true", help="discard what an earlier run wrote into --out")
    p.add_argument("--retrain", nargs="+", default=[], metavar="MODEL", choices=MODELS,
                   help="train these models again (and those trained from them) where their configs changed; "
                        "the other runs are kept, and the same command resumes")
    p.add_argument("--real", metavar="DIR", help="also score RAFT-Stereo on RGB and SGBM on this RGB stereo benchmark "
                   "folder (Middlebury, ETH3D, KITTI layouts: data/README.md; e.g. benchmarks.middlebury2003's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--debug", action="store_true", help="full tracebacks")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body() -> int:
        run(args.out, quick=args.quick, fresh=args.fresh, retrain=args.retrain, publish=args.publish,
            real=args.real, progress=not args.no_progress)
        return 0
    return run_command(PROG, body, debug=args.debug,
                       interrupted=lambda: f"rerun the same command to resume into {args.out}")

