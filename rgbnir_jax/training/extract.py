"""The trained model of a run as a checkpoint file: `extract(workdir, out)`, whose command line is
`python -m rgbnir_jax.cli.extract WORKDIR OUT`.

Reads the run's resolved config (`WORKDIR/config.json`) and its latest checkpoint, and writes the model's
variables with its architecture and a digest (`OUT.npz` or `OUT.safetensors`: the reference's key names; a
name without a suffix: an orbax directory; other suffixes are refused), which `load_stereo_model`,
`load_feature_fusion_model` or `load_image_fusion_model` read back with no configuration given.  For the
image-fusion task that is HSVNet (the frozen RAFT-Stereo is not written).  OUT is never a folder or file
extract did not write (the workdir itself, say); `overwrite=True` replaces an earlier extract's output.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys

import ml_collections

from rgbnir_jax.checkpoint import save_variables
from rgbnir_jax.checkpoint.saving import check_target
from rgbnir_jax.training.checkpointing import read_run_state
from rgbnir_jax.training.config import architecture, hsvnet_architecture
from rgbnir_jax.training.describe import describe_pipeline


def extract(workdir, out, *, step: int | None = None, half: bool = False, overwrite: bool = False) -> pathlib.Path:
    """Write the model of run `workdir` (its latest checkpoint, or `step`) to `out`; returns `out`.

    Raises ValueError (nothing written) when `out` names an unknown format or something extract did not write.
    """
    workdir = pathlib.Path(workdir)
    if not (workdir / "config.json").exists():
        raise FileNotFoundError(f"{workdir}: no config.json (not a train.py workdir?)")
    check_target(pathlib.Path(out).absolute(), overwrite)  # before the restore: refuse early
    cfg = ml_collections.ConfigDict(json.loads((workdir / "config.json").read_text()))
    step, state = read_run_state(workdir, step)
    variables = {"params": state["params"], **state.get("model_state", {})}
    if cfg.task == "image_fusion":
        variables = {c: v["fusion"] for c, v in variables.items() if "fusion" in v}
        kind, config = "image_fusion", dataclasses.asdict(hsvnet_architecture(cfg))
    else:
        kind, config = cfg.task, dataclasses.asdict(architecture(cfg))
    meta = {"kind": kind, "config": config, "step": step, "trained": training_record(cfg, step)}
    return save_variables(out, variables, meta, half=half, overwrite=overwrite)


def training_record(cfg, step: int) -> dict:
    """What the weights were trained on, kept in their metadata (eval.py's labels and size caveats): the crop
    (H, W), the first source's frame size (H, W) where it has one (procedural scenes), a one-line description
    of the sources, and the step."""
    data = ml_collections.ConfigDict(cfg.data.to_dict())
    data.mixed = [ml_collections.ConfigDict(dict(s)) for s in data.get("mixed") or []]  # JSON: plain dicts in lists
    first = data.train
    frame = [int(first.height), int(first.width)] if first.kind == "procedural" else None
    return {"crop": [int(v) for v in data.crop], "frame_size": frame, "step": int(step),
            "data": describe_pipeline(data)[0].removeprefix("source: ")}


if __name__ == "__main__":  # the command moved to the command-line layer, above this one
    print("python -m rgbnir_jax.training.extract is now python -m rgbnir_jax.cli.extract", file=sys.stderr)
    sys.exit(2)
