"""Finding and loading the learned models' weights for the evaluation.

Each model is taken from its flag when given (a missing path is an error: the user asked for it), else from
the first match in the checkpoint folder (default `checkpoints/`), else from the committed demo weights
(`checkpoints/demo/`, small models trained on procedural data; `--no-demo` turns that off, and their rows are
labelled), else it is skipped with the reason:

| model           | flag               | searched in the folder (`.pth`, `.pt`, `.npz`, `.safetensors`, orbax dir) |
| --------------- | ------------------ | ------------------------------------------------------------------------- |
| RAFT-Stereo     | `--raft-stereo`    | `raftstereo-*`, `raft_stereo*`, `raft-stereo*`                            |
| image fusion    | `--image-fusion`   | `model_image_fusion*`, `image_fusion*`                                    |
| feature fusion  | `--feature-fusion` | `model_feature_fusion*`, `feature_fusion*`                                |

Released names: `raftstereo-middlebury.pth` (preferred among `raftstereo-*`), `model_image_fusion.pth`,
`model_feature_fusion.pth` (reference notes, sections 1 and 2).  `.pth` files need the `torch` extra.
"""

from __future__ import annotations

import functools
import pathlib
from typing import Any, Callable

from rgbnir_jax.checkpoint import read_metadata
from rgbnir_jax.inference import DEMO_WEIGHTS, load_feature_fusion_model, load_image_fusion_model, load_stereo_model

DEFAULT_CHECKPOINT_DIR = pathlib.Path("checkpoints")
SUFFIXES = (".pth", ".pt", ".npz", ".safetensors", "")  # "" = an orbax checkpoint directory
PATTERNS = {
    "raft": ("raftstereo-middlebury*", "raftstereo-*", "raft_stereo*", "raft-stereo*"),
    "image_fusion": ("model_image_fusion*", "image_fusion*"),
    "feature_fusion": ("model_feature_fusion*", "feature_fusion*"),
}
DEMO_KINDS = {"raft": "raft_stereo", "image_fusion": "image_fusion", "feature_fusion": "feature_fusion"}
FLAGS = {"raft": "--raft-stereo", "image_fusion": "--image-fusion", "feature_fusion": "--feature-fusion"}


def find_checkpoint(folder, model: str) -> pathlib.Path | None:
    """The first file (or orbax directory) in `folder` matching `model`'s patterns, or None."""
    if model not in PATTERNS:
        raise ValueError(f"model must be one of {sorted(PATTERNS)}, got {model!r}")
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        return None
    for pattern in PATTERNS[model]:
        for path in sorted(folder.glob(pattern)):
            if path.suffix.lower() in SUFFIXES and (path.is_file() or path.is_dir()):
                return path
    return None


def is_demo(path) -> bool:
    """Whether `path` is one of the committed demo weights (trained on procedural data, not the paper's)."""
    return pathlib.Path(path).resolve() in {p.resolve() for p in DEMO_WEIGHTS.values()}


def training_record(path) -> dict:
    """The training record `training.extract` stored in weights trained here ({} for other weights or no path)."""
    return (read_metadata(path).get("trained") or {}) if path is not None else {}


def weights_label(path) -> str:
    """What a learned row's weights are, for the tables: "; demo weights, trained here on 160 x 224 crops of
    240 x 320 frames (...) for 1200 steps (configs/ordering_*.py), not the paper's" for the committed demo weights;
    "; weights NAME" for any other file (e.g. "; weights model_feature_fusion.pth"), with the training record
    when they were trained here; "" for no path."""
    if path is None:
        return ""
    trained, what = training_record(path), ""
    if trained:
        crop, frame = trained.get("crop"), trained.get("frame_size")
        size = f" on {crop[0]} x {crop[1]} crops" if crop else ""
        size += f" of {frame[0]} x {frame[1]} frames" if crop and frame else ""
        what = f", trained here{size} ({trained.get('data', 'own data')}) for {trained.get('step', '?')} steps"
    if is_demo(path):  # with a record: published by `python -m rgbnir_jax.experiments.ordering --publish`
        recipe = "configs/ordering_*.py" if trained else "configs/demo_*.py"
        return f"; demo weights{what or ' trained on procedural data'} ({recipe}), not the paper's"
    return f"; weights {pathlib.Path(path).name}{what}"


def size_caveat(name: str, path, frame_size) -> str:
    """A one-line caveat when the frames are much larger or smaller than the size `path`'s weights were trained
    at (their frame size, else crop, from the training record; over 2x or under 0.5x in height or width), else
    "" (also when the weights carry no record, e.g. the paper's)."""
    trained = training_record(path)
    size = trained.get("frame_size") or trained.get("crop")
    if not size:
        return ""
    ratios = [f / t for f, t in zip(frame_size, size)]
    if all(0.5 <= r <= 2.0 for r in ratios):
        return ""
    return (f"caveat: {name}'s weights were trained at {size[0]} x {size[1]}, these frames are "
            f"{frame_size[0]} x {frame_size[1]} ({max(ratios, key=lambda r: abs(r - 1)):.2g}x): expect weaker "
            "results than at their own size")


def resolve_checkpoints(folder=DEFAULT_CHECKPOINT_DIR, explicit: dict[str, Any] | None = None, *,
                        demo: bool = True) -> tuple[dict[str, pathlib.Path], dict[str, str]]:
    """({model: path} found, {model: reason} not found) from explicit paths, the folder and, with `demo`,
    the committed demo weights (`checkpoints/demo/`) as the last resort.

    Raises ValueError naming the flag when an explicit path does not exist.
    """
    explicit = explicit or {}
    found, reasons = {}, {}
    for model in PATTERNS:
        given = explicit.get(model)
        if given:
            path = pathlib.Path(given)
            if not path.exists():
                raise ValueError(f"{FLAGS[model]}: checkpoint {path} does not exist")
            found[model] = path
            continue
        path = find_checkpoint(folder, model)
        if path is None and demo and DEMO_WEIGHTS[DEMO_KINDS[model]].exists():
            path = DEMO_WEIGHTS[DEMO_KINDS[model]]
        if path is None:
            names = " or ".join(PATTERNS[model][1:])
            reasons[model] = f"no weights: {FLAGS[model]} not given and no {names} in {folder}/"
        else:
            found[model] = path
    return found, reasons


def _loaders() -> dict[str, Callable]:
    # The centred crop keeps fused images aligned with the ground truth at sizes that need padding.
    fuse_aligned = functools.partial(load_image_fusion_model, release_crop=False)
    return {"raft": load_stereo_model, "image_fusion": fuse_aligned, "feature_fusion": load_feature_fusion_model}


def load_models(paths: dict[str, pathlib.Path], needed: set[str]) -> tuple[dict[str, Any], dict[str, str]]:
    """Load the `needed` models found in `paths`: ({model: object}, {}) (the second for compatibility).

    A checkpoint that fails to load (wrong tensors, PyTorch missing for a `.pth`, an unreadable or damaged
    file) is an error naming the flag and the file: a method is never skipped because its weights are bad.
    """
    loaders = _loaders()
    models: dict[str, Any] = {}
    for model in sorted(needed):
        if model not in paths:
            continue
        try:
            models[model] = loaders[model](str(paths[model]))
        except (ValueError, OSError, ImportError, KeyError, TypeError) as err:
            text = " ".join(str(err.args[0] if isinstance(err, KeyError) and err.args else err).split())
            raise ValueError(f"{FLAGS[model]}: could not load {paths[model]}: {text}") from err
    return models, {}
