"""`open_dataset(root, **options)`: one entry point for every on-disk format, detected from the folder."""

from __future__ import annotations

import pathlib

from .benchmarks import KittiDataset, MiddleburyDataset, find_kitti_root, find_middlebury_scenes
from .errors import DataError
from .released import ReleasedDataset, find_sequences
from .sceneflow import SceneFlowDataset, find_sceneflow_scenes

__all__ = ["open_dataset", "detect_format", "DEFAULT_ROOT", "FORMATS"]

DEFAULT_ROOT = pathlib.Path("data")
FORMATS = ("auto", "sceneflow", "released", "middlebury", "eth3d", "kitti")


def detect_format(root) -> str:
    """"sceneflow" for SceneFlow scene folders (RGB_cleanpass/left), "released" for the released layout
    (frame folders + HDF5; real and rendered synthetic data alike), "middlebury" for Middlebury 2014 / ETH3D
    scenes (im0.png, im1.png, calib.txt), "kitti" for a KITTI 2012 / 2015 folder."""
    root = pathlib.Path(root)
    if not root.exists():
        raise DataError(f"{root}: dataset folder does not exist")
    if (root / "RGB_cleanpass").is_dir() or (root / "RGB_finalpass").is_dir():
        return "sceneflow"
    if any(root.glob("*.hdf5")) or find_sequences(root):
        return "released"
    if find_kitti_root(root):
        return "kitti"
    if find_middlebury_scenes(root):
        return "middlebury"
    if find_sceneflow_scenes(root):
        return "sceneflow"
    raise DataError(f"{root}: no known dataset layout (no HDF5 files, SceneFlow RGB_cleanpass, Middlebury/ETH3D "
                    f"calib.txt scenes or KITTI image_2/colored_0 folders)")


def open_dataset(root=DEFAULT_ROOT, *, format: str = "auto", **options):  # noqa: A002 -- a format name
    """Open the dataset at `root`: an object with `len()` and `[i]` -> dict.

    Every item has `rgb_left`, `rgb_right` (H, W, 3) uint8, `nir_left`, `nir_right` (H, W, 1) uint8,
    `frame_id` (str), `disparity` (H, W) float32 (left view, pixels, NaN where unknown), `condition`
    ("day", "night", "indoor", "dark-indoor" or "unknown") and `calibration` (dict with `fx` (px),
    `baseline_m`, `K_left` 3x3) and the supervision fields `lidar` (bool: the ground truth is the sparse
    LiDAR points) and `dense_gt` ("exact", "pseudo" or "none"); released-layout items add `lidar_uvd`
    (M, 3: u, v, disparity), `exposure` and `attrs`.  The RGB benchmarks (Middlebury, ETH3D, KITTI;
    `benchmarks.py`) have no NIR keys and add `benchmark` and, where given, `mask_nocc`.

    Args:
      root: a SceneFlow scene folder (or a folder above several), or a released-layout sequence folder (or
        a folder above several).  Default `data/`.
      format: "auto", "sceneflow", "released", "middlebury", "eth3d" or "kitti" ("auto" tells Middlebury
        and ETH3D scenes apart by path and calibration, `benchmarks.middlebury_or_eth3d`).
      **options: passed to `SceneFlowDataset` or `ReleasedDataset` (their docstrings list them).
    """
    kind = detect_format(root) if format == "auto" else format
    if kind == "sceneflow":
        return SceneFlowDataset(root, **options)
    if kind == "released":
        return ReleasedDataset(root, **options)
    if kind in ("middlebury", "eth3d", "kitti"):
        if options:
            raise ValueError(f"the {kind} reader takes no options, got {sorted(options)}")
        if kind == "kitti":
            return KittiDataset(root)
        return MiddleburyDataset(root, benchmark=None if format == "auto" else kind)
    raise ValueError(f"format must be one of {FORMATS}, got {format!r}")
