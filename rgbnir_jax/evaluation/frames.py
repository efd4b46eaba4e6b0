"""Each frame of a dataset named by its path relative to the dataset's root, without reading any frame.

`frame_paths(dataset)` is what `eval.py` records as the frame list of a run (so a rerun on a folder whose
frames changed is refused) and what `rgbnir-stereo --sequence` names its outputs after (subfolders mirrored,
so two sequences with the same frame names do not overwrite each other).  It knows the readers of
`rgbnir_jax.data` by the frame tables they keep; for any other dataset it returns None.
"""

from __future__ import annotations

import hashlib
import pathlib
from typing import Any


def _relative(path: Any, root: pathlib.Path) -> str:
    path = pathlib.Path(path)
    try:
        rel = path.resolve().relative_to(root.resolve())
    except ValueError:
        rel = pathlib.Path(path.name)
    return rel.as_posix() if str(rel) != "." else path.name


def frame_paths(dataset: Any) -> list[str] | None:
    """One name per item (`dataset[i]`), '/'-separated relative to the root, or None when unknown.

    Released layout: `<sequence>/<frame>` (just `<frame>` when the root is the sequence folder); SceneFlow:
    `<scene folder>/<frame>` (with `_<k>` per render when there are several); Middlebury / ETH3D: the scene
    folder; KITTI: the frame's file stem.  A `_FirstFrames`-like wrapper (`dataset`, `count`) is followed.
    """
    inner = getattr(dataset, "dataset", None)
    if inner is not None and hasattr(dataset, "count"):
        names = frame_paths(inner)
        return None if names is None else names[:dataset.count]
    root = getattr(dataset, "root", None)
    frames = getattr(dataset, "frames", None)
    if root is None:
        return None
    root = pathlib.Path(root)
    kind = type(dataset).__name__
    if kind == "ReleasedDataset" and frames is not None:
        return [_relative(pathlib.Path(seq) / fid, root) for seq, fid, _ in frames]
    if kind == "SceneFlowDataset" and frames is not None:
        n = int(getattr(dataset, "renders_per_frame", 1))
        names = [f"{_relative(scene, root)}/{frame}" for scene, frame in frames]
        return [f"{name}_{k}" if n > 1 else name for name in names for k in range(n)]
    if kind == "MiddleburyDataset":
        return [_relative(scene, root) for scene in dataset.scenes]
    if kind == "KittiDataset" and frames is not None:
        return [pathlib.Path(name).stem for name in frames]
    return None


def frame_list_digest(names: list[str] | None) -> str | None:
    """`sha256:<hex>` of the frame list (one name a line), None when the list is unknown."""
    if names is None:
        return None
    return "sha256:" + hashlib.sha256("\n".join(names).encode()).hexdigest()
