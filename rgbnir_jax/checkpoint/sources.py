"""Where checkpoints come from: `.pth` (PyTorch), `.npz`, `.safetensors`, mappings, orbax directories."""

from __future__ import annotations

import os
import pathlib
from typing import Any, Mapping

import numpy as np

STATE_DICT_KEYS = ("model_state_dict", "state_dict")  # containers the releases use around the tensors


def _unwrap(obj: Any) -> Mapping[str, Any]:
    for key in STATE_DICT_KEYS:
        if isinstance(obj, Mapping) and key in obj and isinstance(obj[key], Mapping):
            return obj[key]
    return obj


def _read_pth(path: pathlib.Path) -> dict[str, np.ndarray]:
    try:
        import torch
    except ImportError as err:
        raise ImportError(f"reading the PyTorch checkpoint {path} needs PyTorch; install the extra with "
                          "`pip install 'rgbnir-jax[torch]'` (the CPU build is enough), or convert it to .npz "
                          "or .safetensors elsewhere") from err
    obj = _unwrap(torch.load(path, map_location="cpu", weights_only=True))
    return {k: v.detach().cpu().numpy() for k, v in obj.items() if hasattr(v, "detach")}


def read_state_dict(source: str | os.PathLike | Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Tensors of a checkpoint under their reference names, as numpy arrays.

    Accepts a mapping name -> array, or a path to a `.pth`/`.pt` (PyTorch; a dict holding
    `model_state_dict` or `state_dict` is unwrapped), `.npz` (keys may carry a `state_dict/` prefix, as the
    parity fixtures do) or `.safetensors` file.
    """
    if isinstance(source, Mapping):
        return {k: np.asarray(v.detach().cpu().numpy() if hasattr(v, "detach") else v)
                for k, v in _unwrap(source).items()}
    path = pathlib.Path(source)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    suffix = path.suffix.lower()
    if suffix in (".pth", ".pt", ".tar", ".ckpt"):
        return _read_pth(path)
    if suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            prefix = "state_dict/"
            names = [k for k in data.files if k.startswith(prefix)] or data.files
            return {k[len(prefix):] if k.startswith(prefix) else k: data[k] for k in names
                    if k != "meta_json"}
    if suffix == ".safetensors":
        from safetensors.numpy import load_file
        return load_file(str(path))
    raise ValueError(f"checkpoint {path}: unknown format {suffix!r}; expected .pth, .npz, .safetensors or an "
                     "orbax checkpoint directory")


def save_variables(path: str | os.PathLike, variables: Any) -> pathlib.Path:
    """Save a variables tree as an orbax checkpoint directory (atomically; overwrites)."""
    import orbax.checkpoint as ocp

    path = pathlib.Path(path).absolute()
    with ocp.StandardCheckpointer() as checkpointer:
        checkpointer.save(path, variables, force=True)
    return path


def restore_variables(path: str | os.PathLike, template: Any) -> Any:
    """Restore an orbax checkpoint directory written by `save_variables` into `template`'s structure."""
    import jax
    import orbax.checkpoint as ocp

    path = pathlib.Path(path).absolute()
    abstract = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), template)
    with ocp.StandardCheckpointer() as checkpointer:
        try:
            return checkpointer.restore(path, abstract)
        except (ValueError, KeyError) as err:
            raise ValueError(f"orbax checkpoint {path} does not fit this model: {err}") from err
