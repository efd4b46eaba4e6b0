"""Writing a model's variables: the path's suffix picks the format, and saving replaces only what it wrote.

`NAME.npz` (reference-named tensors, float16 with `half`; the metadata as the `meta_json` entry),
`NAME.safetensors` (the metadata under `rgbnir_meta` in its header), or a path without a suffix: an orbax
directory (the metadata in `rgbnir_meta.json` inside); any other suffix is refused.  The metadata carries
`digest` (`digest.tensor_digest`), which every load checks.  An existing target is replaced only with
`overwrite=True` and only when `save_variables` wrote it, so a training workdir or a user's folder is never
wiped.  Every format is written under a hidden temporary name beside the target and renamed into place (files
by `files.atomic.write_atomically`), so an interrupted or failed save leaves the previous checkpoint as it was.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import shutil
from typing import Any, Iterator, Mapping

import numpy as np
import safetensors
import safetensors.numpy

from rgbnir_jax.checkpoint.convert import variables_to_state_dict
from rgbnir_jax.checkpoint.digest import DIGEST_KEY, tensor_digest
from rgbnir_jax.files.atomic import write_atomically

META_FILE = "rgbnir_meta.json"  # inside an orbax directory; `meta_json` inside an .npz
NPZ_META = "meta_json"
SAFETENSORS_META = "rgbnir_meta"
FILE_FORMATS = {".npz": "npz", ".safetensors": "safetensors"}


def save_format(path: pathlib.Path) -> str:
    """'npz', 'safetensors' or 'orbax' (no suffix); ValueError for any other suffix."""
    suffix = path.suffix.lower()
    if suffix in FILE_FORMATS:
        return FILE_FORMATS[suffix]
    if not suffix:
        return "orbax"
    raise ValueError(f"{path}: cannot tell the format from the suffix {suffix!r}; save to NAME.npz, "
                     "NAME.safetensors, or a folder name without a suffix (an orbax checkpoint)")


def stored_metadata(path: pathlib.Path) -> dict | None:
    """The metadata `save_variables` wrote into `path` (file or folder), or None when it did not write it."""
    try:
        if path.is_dir():
            meta = path / META_FILE
            return json.loads(meta.read_text()) if meta.is_file() else None
        if path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as data:
                return json.loads(str(data[NPZ_META])) if NPZ_META in data.files else None
        if path.suffix.lower() == ".safetensors":
            with safetensors.safe_open(str(path), "np") as f:
                text = (f.metadata() or {}).get(SAFETENSORS_META)
            return json.loads(text) if text else None
    except Exception:  # noqa: BLE001 -- unreadable, truncated, not ours: not one of our outputs
        return None
    return None


ORBAX_ENTRIES = ("d", "manifest.ocdbt", "commit_success.txt", "array_metadatas")  # besides _* and ocdbt.*


def _written_by_save(folder: pathlib.Path, meta: dict) -> bool:
    """Every entry of an orbax folder is one the save wrote (listed in its metadata, or orbax's own names for
    folders saved before the list was kept): a file a user added there makes it not replaceable."""
    listed = meta.get("files")
    own = (lambda name: name in listed) if listed is not None else \
        (lambda name: name.startswith(("_", "ocdbt.")) or name in ORBAX_ENTRIES)
    return all(entry.name == META_FILE or own(entry.name) for entry in folder.iterdir())


def is_own_output(path: pathlib.Path) -> bool:
    """Whether `path` is a checkpoint `save_variables` wrote (its metadata names the model kind) and, for a
    folder, holds nothing else."""
    meta = stored_metadata(path)
    if not (isinstance(meta, dict) and "kind" in meta):
        return False
    return _written_by_save(path, meta) if path.is_dir() else True


def check_target(path: pathlib.Path, overwrite: bool) -> None:
    """Refuse (ValueError, one line) to write where saving would destroy something it did not write."""
    fmt = save_format(path)
    if not path.exists():
        return
    if fmt == "orbax" and path.is_dir() and not any(path.iterdir()):
        return  # an empty folder holds nothing to lose
    if fmt != "orbax" and path.is_dir():
        raise ValueError(f"{path} is a folder; a {fmt} checkpoint is a file: choose another name")
    if fmt == "orbax" and not path.is_dir():
        raise ValueError(f"{path} is a file; an orbax checkpoint is a folder: choose another name")
    if not is_own_output(path):
        what = "a non-empty folder" if path.is_dir() else "a file"
        raise ValueError(f"{path} is {what} this project's save did not write (or holds files it did not "
                         "write); refusing to replace it (choose a new name or an empty folder)")
    if not overwrite:
        raise ValueError(f"{path} already holds a saved checkpoint; pass overwrite=True (--overwrite) to "
                         "replace it")


@contextlib.contextmanager
def _staged_folder(path: pathlib.Path) -> Iterator[pathlib.Path]:
    """A hidden temporary folder beside `path`, swapped in for it when the block succeeds (the old folder put
    back if the swap fails), removed when the block fails."""
    tmp, old = (path.parent / f".{path.name}.{what}-{os.getpid()}" for what in ("saving", "replaced"))
    for leftover in (tmp, old):
        shutil.rmtree(leftover, ignore_errors=True)
    try:
        yield tmp
        if path.is_dir():
            path.rename(old)  # checked by `check_target`: empty, or our own output
        tmp.rename(path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not path.exists():
            old.rename(path)
        raise
    shutil.rmtree(old, ignore_errors=True)


def save_variables(path: str | os.PathLike, variables: Any, metadata: Mapping[str, Any] | None = None, *,
                   half: bool = False, overwrite: bool = False) -> pathlib.Path:
    """Save a variables tree to `path` in the format its suffix names (module doc); returns the path.  `metadata`
    (JSON-able) comes back from `read_metadata` with `digest` added; `half` stores float32 tensors as float16
    (files only).  ValueError before anything is written for an unknown suffix or a target not replaceable."""
    path = pathlib.Path(path).absolute()
    fmt = save_format(path)
    check_target(path, overwrite)
    if half and fmt == "orbax":
        raise ValueError("half=True stores float16 tensors in an .npz or .safetensors file, not an orbax folder")
    tensors = variables_to_state_dict(variables)
    if half:
        tensors = {k: v.astype(np.float16) if v.dtype == np.float32 else v for k, v in tensors.items()}
    meta = json.dumps({**dict(metadata or {}), DIGEST_KEY: tensor_digest(tensors)})
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "npz":
        def write(tmp):
            with open(tmp, "wb") as f:  # a file object: np.savez would add .npz to the temporary's name
                np.savez_compressed(f, **{NPZ_META: np.array(meta)}, **tensors)
        write_atomically(path, write)
    elif fmt == "safetensors":
        write_atomically(path, safetensors.numpy.save({k: np.ascontiguousarray(v) for k, v in tensors.items()},
                                                      metadata={SAFETENSORS_META: meta}))
    else:
        import orbax.checkpoint as ocp  # only where an orbax folder is met: a slow import
        with _staged_folder(path) as tmp:
            with ocp.StandardCheckpointer() as checkpointer:
                checkpointer.save(tmp, variables)
            files = sorted(entry.name for entry in tmp.iterdir())
            (tmp / META_FILE).write_text(json.dumps({**json.loads(meta), "files": files}))
    return path
