"""Where checkpoints come from: `.pth` (PyTorch), `.npz`, `.safetensors`, mappings, orbax directories.  A file
that is not what its name says (truncated, flipped bytes, a missing shard, a training workdir) raises
`UnreadableCheckpointError`, one line naming the path and the problem; a stored digest is checked
(`CheckpointCorruptError`).
"""

from __future__ import annotations

import json
import os
import pathlib
from typing import Any, Mapping

import numpy as np
import safetensors.numpy

from rgbnir_jax.checkpoint.convert import variables_to_state_dict
from rgbnir_jax.checkpoint.digest import check_tensor_digest
from rgbnir_jax.checkpoint.saving import META_FILE, NPZ_META, stored_metadata

__all__ = ["UnreadableCheckpointError", "read_metadata", "read_state_dict"]

STATE_DICT_KEYS = ("model_state_dict", "state_dict")  # containers the releases use around the tensors


class UnreadableCheckpointError(ValueError):
    """A checkpoint file or folder cannot be read as the format its name says."""


def _unwrap(obj: Any) -> Mapping[str, Any]:
    for key in STATE_DICT_KEYS:
        if isinstance(obj, Mapping) and key in obj and isinstance(obj[key], Mapping):
            return obj[key]
    return obj


def _reason(err: BaseException) -> str:
    lines = str(err).strip().splitlines()
    text = " ".join(lines[0].split()) if lines else ""
    return f"{type(err).__name__}: {text[:200]}" if text else type(err).__name__


def _read_pth(path: pathlib.Path) -> dict[str, np.ndarray]:
    try:
        import torch
    except ImportError as err:
        raise ImportError(f"reading the PyTorch checkpoint {path} needs PyTorch; install the extra with "
                          "`pip install 'rgbnir-jax[torch]'` (the CPU build is enough), or convert it to .npz "
                          "or .safetensors elsewhere") from err
    try:
        obj = _unwrap(torch.load(path, map_location="cpu", weights_only=True))
    except Exception as err:  # noqa: BLE001 -- pickle, zip and torch's own errors all mean "not readable"
        raise UnreadableCheckpointError(f"checkpoint {path} is not a readable PyTorch file ({_reason(err)})") \
            from err
    if not isinstance(obj, Mapping):
        raise UnreadableCheckpointError(f"checkpoint {path} holds a {type(obj).__name__}, not a state dict")
    return {k: v.detach().cpu().numpy() for k, v in obj.items() if hasattr(v, "detach")}


def _read_npz(path: pathlib.Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            prefix = "state_dict/"
            names = [k for k in data.files if k.startswith(prefix)] or data.files
            return {k[len(prefix):] if k.startswith(prefix) else k: data[k] for k in names if k != NPZ_META}
    except Exception as err:  # noqa: BLE001 -- BadZipFile (truncated), bad CRC (flipped bytes), bad headers
        raise UnreadableCheckpointError(f"checkpoint {path} is not a readable .npz file, truncated or damaged "
                                        f"({_reason(err)})") from err


def _read_safetensors(path: pathlib.Path) -> dict[str, np.ndarray]:
    try:
        return safetensors.numpy.load_file(str(path))
    except Exception as err:  # noqa: BLE001 -- SafetensorError and friends
        raise UnreadableCheckpointError(f"checkpoint {path} is not a readable .safetensors file, truncated or "
                                        f"damaged ({_reason(err)})") from err


def _restore_raw(path: pathlib.Path) -> Any:
    if (path / "config.json").is_file() and (path / "checkpoints").is_dir():
        raise UnreadableCheckpointError(
            f"{path} is a train.py workdir, not a model checkpoint; write its model with `python -m "
            f"rgbnir_jax.cli.extract {path} OUT.npz` and load OUT.npz")
    try:
        import orbax.checkpoint as ocp  # only where an orbax folder is met: a slow import
        with ocp.StandardCheckpointer() as checkpointer:
            return checkpointer.restore(path.absolute())
    except Exception as err:  # noqa: BLE001 -- a missing shard or metadata file, bad bytes, not orbax at all
        raise UnreadableCheckpointError(f"{path} is not a readable orbax checkpoint directory (missing or "
                                        f"damaged files? {_reason(err)})") from err


def read_state_dict(source: str | os.PathLike | Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Tensors of a checkpoint under their reference names, as numpy arrays: from a mapping name -> array, an orbax
    directory (its flax variables renamed), or a `.pth` / `.pt` (a `model_state_dict` / `state_dict` unwrapped),
    `.npz` (keys may carry a `state_dict/` prefix) or `.safetensors` file; a stored digest is checked."""
    if isinstance(source, Mapping):
        return {k: np.asarray(v.detach().cpu().numpy() if hasattr(v, "detach") else v)
                for k, v in _unwrap(source).items()}
    path = pathlib.Path(source)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    suffix = path.suffix.lower()
    if path.is_dir():
        tensors = variables_to_state_dict(_restore_raw(path))
    elif suffix in (".pth", ".pt", ".tar", ".ckpt"):
        return _read_pth(path)
    elif suffix == ".npz":
        tensors = _read_npz(path)
    elif suffix == ".safetensors":
        tensors = _read_safetensors(path)
    else:
        raise ValueError(f"checkpoint {path}: unknown format {suffix!r}; expected .pth, .npz, .safetensors or "
                         "an orbax checkpoint directory")
    check_tensor_digest(tensors, read_metadata(path), f"checkpoint {path}")
    return tensors


def read_metadata(source: Any) -> dict:
    """The metadata `save_variables` stored with a checkpoint ({} for other sources and formats)."""
    if source is None or isinstance(source, Mapping):
        return {}
    path = pathlib.Path(source)
    if path.is_dir() and (path / META_FILE).exists():
        try:
            meta = json.loads((path / META_FILE).read_text())
        except (OSError, ValueError) as err:
            raise UnreadableCheckpointError(f"checkpoint {path}: unreadable metadata {META_FILE} ({err})") from err
    else:
        meta = stored_metadata(path) if path.is_file() else None
    if meta is None:
        return {}
    if not isinstance(meta, dict):
        raise UnreadableCheckpointError(f"checkpoint {path}: its metadata is a {type(meta).__name__}, not a mapping")
    return meta
