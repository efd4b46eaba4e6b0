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

`load_models` loads every model before the evaluation starts; `open_models` (what `eval.py` uses) loads
those of the first method, and reads and checks the files `model.save` wrote for the others (the demo
weights among them) without building them: their variables, a shape trace of the network each, are made
when their first method runs (`PendingModel`), so that the first result does not wait for them.
"""

from __future__ import annotations

import functools
import pathlib
from typing import Any, Callable

import numpy as np

from rgbnir_jax.checkpoint import read_metadata, tensor_digest
from rgbnir_jax.inference import DEMO_WEIGHTS, load_feature_fusion_model, load_image_fusion_model, load_stereo_model
from rgbnir_jax.inference.loading import read_source
from rgbnir_jax.inference.programs import resolved_kernels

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


LOAD_ERRORS = (ValueError, OSError, ImportError, KeyError, TypeError)


def _load_error(model: str, path, err: BaseException) -> ValueError:
    text = " ".join(str(err.args[0] if isinstance(err, KeyError) and err.args else err).split())
    return ValueError(f"{FLAGS[model]}: could not load {path}: {text}")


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
        except LOAD_ERRORS as err:
            raise _load_error(model, paths[model], err) from err
    return models, {}


class PendingModel:
    """A model whose checkpoint has been read and checked but whose variables are built at its first use.

    Made by `open_models` for a file `model.save` wrote for this model (its metadata names the model and
    the tensors' digest, checked on reading): everything but matching the tensors to the model's variables
    (a shape trace of the network) is done when it is made, so that `config`, `compute_dtype`, `kernels` and
    `weights_digest` (the digest `MethodRunner.model_identity` records) are known before it loads.  `load()`
    returns the model object (`load_models`' loader, once); a failure is a ValueError naming the flag and the
    file, as in `load_models`.
    """

    def __init__(self, name: str, path: pathlib.Path, config: Any, weights_digest: str):
        self.name, self.path, self.config, self.weights_digest = name, path, config, weights_digest
        self.kernels = resolved_kernels("auto", "float32")  # what `_loaders()` builds the model with
        self.compute_dtype = self.kernels.dtype.name
        self._model = None

    def load(self) -> Any:
        if self._model is None:
            try:
                self._model = _loaders()[self.name](str(self.path))
            except LOAD_ERRORS as err:
                raise _load_error(self.name, self.path, err) from err
        return self._model


def _widened(value: np.ndarray) -> np.ndarray:
    """A stored tensor as the loaded variable holds it (`checkpoint.to_flax_array`: float16 and float64 as
    float32; the kernels' layout change is undone by `variables_to_state_dict`)."""
    return value.astype(np.float32) if value.dtype in (np.float16, np.float64) else value


def _pending(model: str, path: pathlib.Path) -> PendingModel | None:
    """`path` read and checked as `PendingModel` describes, or None where it is not a file `model.save` wrote
    for `model` (other files are loaded by `load_models`).  Its tensors are exactly the saved model's
    `variables_to_state_dict`, so their digest, widened to float32, is the loaded model's."""
    kind = DEMO_KINDS[model]
    if read_metadata(path).get("kind") != kind:
        return None
    config, state = read_source(kind, str(path))
    return PendingModel(model, path, config, tensor_digest({k: _widened(v) for k, v in state.items()}))


def open_models(paths: dict[str, pathlib.Path], needed: set[str], first: set[str]) -> dict[str, Any]:
    """The `needed` models found in `paths`: those in `first` loaded (`load_models`), the others loaded now
    too unless they come from a file `model.save` wrote (the demo weights, extracted training weights),
    which become `PendingModel`s, read and checked here and built at their first use.  Errors as in
    `load_models`, one line naming the flag and the file, for every file read here."""
    models: dict[str, Any] = {}
    eager = set(first)
    for model in sorted(needed - eager):
        if model not in paths:
            continue
        try:
            pending = _pending(model, paths[model])
        except LOAD_ERRORS as err:
            raise _load_error(model, paths[model], err) from err
        if pending is None:
            eager.add(model)
        else:
            models[model] = pending
    return {**load_models(paths, eager & needed)[0], **models}
