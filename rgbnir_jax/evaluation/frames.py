"""Each frame of a dataset named by its path relative to the dataset's root, and fingerprinted, without reading it.

`frame_paths(dataset)` is the frame list `eval.py` records (a rerun on a folder whose frames changed is refused)
and the names `rgbnir-stereo --sequence` writes its outputs under.  `frame_fingerprints(dataset)` digests each
frame's input files' sizes and modification and status-change times, so a resumed `eval.py` evaluates a frame
whose files changed again.  Both know the readers of `rgbnir_jax.data` by their frame tables; for any other
dataset they return None.

A fingerprint reads only metadata (`os.stat`), not contents: it misses only a rewrite to the same size within
one tick of the file system's clock; `cp -p` and `rsync -a` still change the status-change time.
"""

from __future__ import annotations

import hashlib
import os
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


def _files_under(folder: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else [folder]


def _sceneflow_files(dataset: Any) -> list[list[pathlib.Path]]:
    """Per (scene, frame): the scene's files named after the frame (images, disparities, material and object
    indices) and its `camera_data.txt`."""
    by_scene: dict[pathlib.Path, dict[str, list[pathlib.Path]]] = {}
    out = []
    for scene, frame in dataset.frames:
        scene = pathlib.Path(scene)
        if scene not in by_scene:
            stems: dict[str, list[pathlib.Path]] = {}
            for path in _files_under(scene):
                stems.setdefault(path.stem, []).append(path)
            by_scene[scene] = stems
        out.append(by_scene[scene].get(str(frame), []) + [scene / "camera_data.txt"])
    n = int(getattr(dataset, "renders_per_frame", 1))
    return [files for files in out for _ in range(n)]


def frame_files(dataset: Any) -> list[list[pathlib.Path]] | None:
    """Per item, the files its reading depends on (a missing one counts too), or None: released layout, the
    frame's folder and the sequence's HDF5 file; Middlebury / ETH3D, the scene folder; KITTI, the views, the
    disparity and both calibration files the reader may take; SceneFlow, the frame's files and camera data."""
    inner = getattr(dataset, "dataset", None)
    if inner is not None and hasattr(dataset, "count"):
        files = frame_files(inner)
        return None if files is None else files[:dataset.count]
    root, frames, kind = getattr(dataset, "root", None), getattr(dataset, "frames", None), type(dataset).__name__
    if root is None:
        return None
    root = pathlib.Path(root)
    if kind == "ReleasedDataset" and frames is not None:
        return [_files_under(pathlib.Path(seq) / fid) + [pathlib.Path(h5)] for seq, fid, h5 in frames]
    if kind == "SceneFlowDataset" and frames is not None:
        return _sceneflow_files(dataset)
    if kind == "MiddleburyDataset":
        return [_files_under(pathlib.Path(scene)) for scene in dataset.scenes]
    if kind == "KittiDataset" and frames is not None:
        return [[root / dataset.left_dir / name, root / dataset.right_dir / name, root / dataset.disp_dir / name,
                 root / dataset.calib_dir / (name[:-len("_10.png")] + ".txt"), root / "calib_cam_to_cam.txt"]
                for name in frames]
    return None


def _stat_line(path: pathlib.Path, root: pathlib.Path) -> str:
    try:
        st = os.stat(path)
    except OSError:
        return f"{_relative(path, root)}\tmissing"
    return f"{_relative(path, root)}\t{st.st_size}\t{st.st_mtime_ns}\t{st.st_ctime_ns}"


def frame_fingerprints(dataset: Any) -> list[str] | None:
    """Per item, `stat:<16 hex>`: a digest of its files' relative paths, sizes in bytes and modification and
    status-change times in nanoseconds (`frame_files`; a missing file as missing); None when unknown."""
    files = frame_files(dataset)
    if files is None:
        return None
    while getattr(dataset, "root", None) is None:  # a _FirstFrames-like wrapper: frame_files followed it
        dataset = dataset.dataset
    root = pathlib.Path(dataset.root)
    return ["stat:" + hashlib.sha256("\n".join(sorted(_stat_line(p, root) for p in paths)).encode()
                                     ).hexdigest()[:16] for paths in files]
