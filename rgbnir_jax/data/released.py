"""Reader for the released RGB-NIR dataset's layout (real captures, this project's captures and the rendered
synthetic data alike).

See `layout.py` and `data/README.md` for the layout.  Every HDF5 file in a sequence folder is read and the
`frame/` groups are merged; a frame is the pair (frame folder, HDF5 group) of one id.  Frames flagged with
`align_error` / `exposure_error` are skipped at indexing (`frame_filters`, counted in `filtered`).  Items
follow `open_dataset`'s contract:

- images: `rgb/left.png`, ...; raw `*_distorted.png` views are rectified as the release does (`rectify.py`);
- `disparity`: `disparity/gt` when present (synthetic, `dense_gt="exact"`), else with `supervision="pseudo"`
  the masked `disparity/bpnet` (`dense_gt="pseudo"`), else the LiDAR points rasterised to their pixels
  (`dense_gt="none"`, `lidar=True` when there are points); NaN where unknown;
- `lidar_uvd`: (M, 3) float32 (u, v, disparity) of the LiDAR points in the left view after the occlusion
  filter (`lidar.refine_disparity_points`, alpha, beta); (0, 3) when the frame has no points.  The LiDAR to
  camera matrix: the `lidar_to_camera` argument, else the file's `calibration/lidar_to_left` (this project's
  captures), else the release's (`lidar.DEFAULT_LIDAR_TO_LEFT_MM`).

A capture's working folders are not frames: hidden entries and a folder holding `UNCOMMITTED_MARKER` without
an HDF5 entry (the frame in flight when a capture was killed) are skipped.  A dataset that fails to read (a
Fletcher-32 checksum, a damaged file) is a `DataError` naming the file, the frame and the dataset.
"""

from __future__ import annotations

import collections
import logging
import pathlib

import h5py
import numpy as np

from . import lidar as lidar_mod
from . import rectify
from .errors import DataError, ErrorPolicy
from .frame_filters import frame_error, pseudo_disparity
from .images import read_png
from rgbnir_jax.contract import DISTORTED_SUFFIX, IMAGE_FILES, condition_or_unknown

__all__ = ["ReleasedDataset", "find_sequences", "SUPERVISION", "attribute_text"]

log = logging.getLogger(__name__)

SUPERVISION = ("lidar", "pseudo")
# A capture writes this empty file into a frame folder before the folder becomes visible and removes it once
# the frame's HDF5 entry is committed (`acquisition.storage`).
UNCOMMITTED_MARKER = ".uncommitted"


def find_sequences(root) -> list[pathlib.Path]:
    """Folders at or under `root` that hold at least one `*.hdf5` file, sorted."""
    root = pathlib.Path(root)
    return sorted({p.parent for p in root.rglob("*.hdf5")})


def attribute_text(value) -> str:
    """An HDF5 attribute as text: bytes decoded, a 0-d array's item, anything else `str()`."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray) and value.shape == ():
        return attribute_text(value.item())
    return str(value)


def _dataset(group, key: str, h5_path, fid: str, dtype=None) -> np.ndarray:
    """Dataset `key` of a frame's group as an array; a failed read (checksum) is a DataError naming it."""
    try:
        return np.asarray(group[key], dtype)
    except (OSError, RuntimeError) as e:
        raise DataError(f"{h5_path}: frame {fid}: {key} cannot be read ({' '.join(str(e).split())}): its "
                        "checksum fails or the file is damaged") from e


def _is_frame_dir(path: pathlib.Path) -> bool:
    return not path.name.startswith(".") and path.is_dir() and ((path / "rgb").is_dir() or (path / "nir").is_dir())


_CALIBRATION_SHAPES = {"mtx_left": (3, 3), "mtx_right": (3, 3), "R": (3, 3), "T": (3,)}


def _checked_calibration(h5_path, calib: dict) -> dict:
    """The calibration attributes, each present one finite and of its shape; a DataError naming the file else."""
    for key, shape in _CALIBRATION_SHAPES.items():
        if key not in calib:
            continue
        value = calib[key]
        if value.size != int(np.prod(shape)) or not np.issubdtype(value.dtype, np.number) \
                or not np.all(np.isfinite(value)):
            raise DataError(f"{h5_path}: calibration/{key} must be a finite {' x '.join(map(str, shape))} "
                            f"matrix, got shape {value.shape} ({value.dtype})")
        calib[key] = value.reshape(shape)
    return calib


class ReleasedDataset:
    """Frames of one or more sequence folders (see module doc).

    Args:
      root: a sequence folder or a folder above several.
      lidar_to_camera: 4x4 LiDAR-mm -> left-camera-mm matrix, or a path to a release-style
        `jai_transform_left.npy` (inverted); overrides the files' own `calibration/lidar_to_left`.
      lidar_filter: apply the occlusion filter with `alpha`, `beta` (paper: 0.75, 0.85).
      supervision: "lidar" (default) or "pseudo": use `disparity/bpnet` (with `disparity/bpnet_occ_map`) as
        dense pseudo ground truth where a frame has it; `occ_means` how to read that map.
      filter_errors: skip frames flagged `align_error` / `exposure_error` (`frame_filters`, with
        `max_align_error_ms`, `max_exposure_error` for numeric flags); counted in `filtered`.
      ignore_missing: skip (and count in `missing`) frame folders without an HDF5 entry and entries without
        a folder; otherwise such a mismatch is a `DataError` naming it.
      on_error: "raise" (default) or "skip": a bad HDF5 file (no `frame` or `calibration` group) is dropped
        at indexing, and a bad frame at access is replaced by the next good one; both counted in `skipped`.
      conditions: keep only frames whose `condition` attribute is in this collection.
      densifier: a name registered in `lidar.DENSIFIERS` or a callable; adds `disparity_dense`.
    """

    def __init__(self, root, *, lidar_to_camera=None, lidar_filter: bool = True, alpha: float = 0.75,
                 beta: float = 0.85, supervision: str = "lidar", occ_means: str = "occluded",
                 filter_errors: bool = True, max_align_error_ms: float = 1.0, max_exposure_error: float = 0.0,
                 ignore_missing: bool = False, on_error: str = "raise", conditions=None, densifier=None):
        self.root = pathlib.Path(root)
        if isinstance(lidar_to_camera, (str, pathlib.Path)):
            lidar_to_camera = lidar_mod.load_lidar_to_camera(lidar_to_camera)
        self.lidar_to_camera = None if lidar_to_camera is None else np.asarray(lidar_to_camera, np.float64)
        if self.lidar_to_camera is not None and self.lidar_to_camera.shape != (4, 4):
            raise ValueError(f"lidar_to_camera must be 4x4, got shape {self.lidar_to_camera.shape}")
        if supervision not in SUPERVISION:
            raise ValueError(f"supervision must be one of {SUPERVISION}, got {supervision!r}")
        if occ_means not in ("occluded", "visible"):
            raise ValueError(f"occ_means must be 'occluded' or 'visible', got {occ_means!r}")
        self.lidar_filter, self.alpha, self.beta = lidar_filter, alpha, beta
        self.supervision, self.occ_means, self.densifier = supervision, occ_means, densifier
        self.filter_errors = filter_errors
        self.error_limits = dict(max_align_error_ms=max_align_error_ms, max_exposure_error=max_exposure_error)
        self.policy = ErrorPolicy(on_error)
        self.missing: list[str] = []
        self.filtered: collections.Counter = collections.Counter()  # reason -> frames skipped
        self.filtered_frames: list[tuple[str, str]] = []  # (frame folder, reason)
        self.frames: list[tuple[pathlib.Path, str, pathlib.Path]] = []  # (sequence, frame id, hdf5 file)
        self._rectifications: dict = {}
        sequences = find_sequences(self.root)
        if not sequences:
            raise DataError(f"{self.root}: no HDF5 files found (expected the released dataset's layout)")
        for seq in sequences:
            self._index_sequence(seq, ignore_missing, conditions)
        if self.filtered:
            log.info("%s: skipped %d frames flagged %s (filter_errors=False keeps them)", self.root,
                     sum(self.filtered.values()), dict(self.filtered))
        if not self.frames:
            raise DataError(f"{self.root}: no frames found"
                            + (f" ({dict(self.filtered)} filtered)" if self.filtered else ""))

    def _index_sequence(self, seq: pathlib.Path, ignore_missing: bool, conditions) -> None:
        entries: dict[str, pathlib.Path] = {}
        excluded: set[str] = set()  # left out on purpose: their folders are not "missing" entries
        for h5_path in sorted(seq.glob("*.hdf5")):
            try:
                with h5py.File(h5_path, "r") as f:
                    if "frame" not in f:
                        raise DataError(f"{h5_path}: no 'frame' group")
                    if "calibration" not in f:
                        raise DataError(f"{h5_path}: no 'calibration' group")
                    for fid in f["frame"]:
                        try:
                            attrs = f["frame"][fid].attrs
                        except (KeyError, OSError, RuntimeError) as e:
                            raise DataError(f"{h5_path}: frame {fid} cannot be read ({e}): the file is "
                                            "damaged") from e
                        if fid in entries:
                            raise DataError(f"{h5_path}: frame {fid} also in {entries[fid]}")
                        if conditions is not None and attribute_text(attrs.get("condition", "")) not in conditions:
                            excluded.add(fid)
                            continue
                        reason = frame_error(attrs, **self.error_limits) if self.filter_errors else None
                        if reason is not None:
                            excluded.add(fid)
                            self.filtered[reason] += 1
                            self.filtered_frames.append((str(seq / fid), reason))
                            continue
                        entries[fid] = h5_path
            except (OSError, KeyError, RuntimeError, DataError) as e:  # h5py's errors of a damaged file
                self.policy.handle(e if isinstance(e, DataError) else DataError(f"{h5_path}: {e}"))
        folders = {p.name for p in seq.iterdir() if _is_frame_dir(p)}
        folders -= {name for name in folders - set(entries) if (seq / name / UNCOMMITTED_MARKER).exists()}
        unmatched = [(fid, f"{seq / fid}: frame folder has no entry in the HDF5 files of {seq}")
                     for fid in sorted(folders - set(entries) - excluded)]
        unmatched += [(fid, f"{entries[fid]}: frame {fid} has no folder {seq / fid}")
                      for fid in sorted(set(entries) - folders)]
        for fid, message in unmatched:
            if not ignore_missing:
                raise DataError(message + " (pass ignore_missing=True to skip it)")
            self.missing.append(str(seq / fid))
        self.frames += [(seq, fid, entries[fid]) for fid in sorted(set(entries) & folders)]

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def skipped(self) -> int:
        return self.policy.skipped

    def __getitem__(self, index: int) -> dict:
        if not -len(self) <= index < len(self):
            raise IndexError(index)
        index %= len(self)
        for attempt in range(len(self)):
            try:
                return self.load(self.frames[(index + attempt) % len(self)])
            except DataError as e:
                self.policy.handle(e)
        raise DataError(f"{self.root}: every frame failed to load")

    def _read_images(self, frame_dir: pathlib.Path) -> tuple[dict, set]:
        """The four images, and the keys read from `*_distorted.png` (raw) files."""
        images, raw = {}, set()
        for key, rel in IMAGE_FILES.items():
            path = frame_dir / rel
            distorted = frame_dir / rel.replace(".png", f"{DISTORTED_SUFFIX}.png")
            if not path.exists() and distorted.exists():
                path = distorted
                raw.add(key)
            images[key] = read_png(path, gray=key.startswith("nir"))
        h, w = images["rgb_left"].shape[:2]
        for key, img in images.items():
            if img.shape[:2] != (h, w):
                raise DataError(f"{frame_dir / IMAGE_FILES[key]}: size {img.shape[:2]} differs from {(h, w)}")
        if raw and len(raw) != len(images):
            raise DataError(f"{frame_dir}: mixes raw ({sorted(raw)} as *{DISTORTED_SUFFIX}.png) and undistorted "
                            "images")
        return images, raw

    def _rectification(self, h5_path, calib: dict, size: tuple[int, int], fid: str) -> rectify.Rectification:
        cache_key = (str(h5_path), size)
        if cache_key not in self._rectifications:
            try:
                self._rectifications[cache_key] = rectify.stereo_rectification(calib, size)
            except ValueError as e:
                raise DataError(f"{h5_path}: frame {fid}: cannot rectify its *{DISTORTED_SUFFIX} images: {e}") from e
        return self._rectifications[cache_key]

    def _lidar_matrix(self, h5_path, calib: dict) -> tuple[np.ndarray, str]:
        if self.lidar_to_camera is not None:
            return self.lidar_to_camera, "argument"
        if "lidar_to_left" in calib:
            m = np.asarray(calib["lidar_to_left"], np.float64)
            if m.shape != (4, 4) or not np.all(np.isfinite(m)):
                raise DataError(f"{h5_path}: calibration/lidar_to_left must be a finite 4x4 matrix, got shape "
                                f"{m.shape}")
            return m, "file"
        return lidar_mod.DEFAULT_LIDAR_TO_LEFT_MM, "release"

    def load(self, frame: tuple[pathlib.Path, str, pathlib.Path]) -> dict:
        """Read one (sequence, frame id, hdf5 path) entry into an item dict."""
        seq, fid, h5_path = frame
        images, raw = self._read_images(seq / fid)
        h, w = images["rgb_left"].shape[:2]
        with h5py.File(h5_path, "r") as f:
            name = f"frame/{fid}"
            if name not in f:
                raise DataError(f"{h5_path}: no group {name}")
            try:  # a damaged file fails here: Fletcher-32 (data) and metadata checksums, truncation
                group = f[name]
                calib = _checked_calibration(h5_path, {k: np.asarray(v) for k, v in f["calibration"].attrs.items()})
                for key in ("mtx_left", "mtx_right", "T"):
                    if key not in calib:
                        raise DataError(f"{h5_path}: calibration has no {key!r}")
                points = _dataset(group, "lidar/points", h5_path, fid) if "lidar/points" in group \
                    else np.zeros((0, 3))
                read = lambda key: (_dataset(group, key, h5_path, fid, np.float32)  # noqa: E731
                                    if key in group else None)
                gt = read("disparity/gt")
                pseudo = self.supervision == "pseudo" and "disparity/bpnet" in group
                bpnet, occ = (read("disparity/bpnet"), read("disparity/bpnet_occ_map")) if pseudo else (None, None)
                exposure = {k: float(np.asarray(v)) for k, v in group["image"].attrs.items()} \
                    if "image" in group else {}
                attrs = {k: (np.asarray(v) if not isinstance(v, (str, bytes)) else attribute_text(v))
                         for k, v in group.attrs.items()}
            except (KeyError, OSError, RuntimeError) as e:
                raise DataError(f"{h5_path}: frame {fid} cannot be read ({' '.join(str(e).split())}): the file "
                                "is damaged") from e
        matrix, matrix_source = self._lidar_matrix(h5_path, calib)
        K_left, K_right = calib["mtx_left"].astype(np.float64), calib["mtx_right"].astype(np.float64)
        projection = calib
        extra = {"rectified": bool(raw)}
        if raw:
            rect = self._rectification(h5_path, calib, (w, h), fid)
            for key in raw:
                maps = rect.maps_left if key.endswith("left") else rect.maps_right
                images[key] = rectify.remap(images[key], maps)
            projection = rect.projection_calibration(calib["T"])
            matrix = rect.lidar_to_rectified(matrix)
            K_left, K_right = projection["mtx_left"], projection["mtx_right"]
            extra.update(R1=rect.R1, R2=rect.R2, P1=rect.P1, P2=rect.P2, intrinsics=rect.intrinsics)
        calibration = {**calib, "fx": float(K_left[0, 0]),
                       "baseline_m": float(np.linalg.norm(calib["T"])) / 1000.0, "K_left": K_left,
                       "K_right": K_right, "lidar_to_camera": matrix, "lidar_to_camera_source": matrix_source,
                       **extra}
        try:
            uvd = lidar_mod.project_lidar(points, projection, lidar_to_camera=matrix, image_size=(h, w))["uvd"]
        except ValueError as e:
            raise DataError(f"{h5_path}: frame {fid}: bad LiDAR points ({e})") from e
        if self.lidar_filter and len(uvd):
            uvd = uvd[lidar_mod.refine_disparity_points(uvd, self.alpha, self.beta)]
        for label, disp in (("disparity/gt", gt), ("disparity/bpnet", bpnet), ("disparity/bpnet_occ_map", occ)):
            if disp is not None and disp.shape != (h, w):
                raise DataError(f"{h5_path}: frame {fid}: {label} has shape {disp.shape}, images {(h, w)}")
        if gt is not None and not np.all(np.isfinite(gt)):
            raise DataError(f"{h5_path}: frame {fid}: disparity/gt has {int((~np.isfinite(gt)).sum())} "
                            "non-finite values")
        if gt is not None:
            disparity, dense_gt, lidar = gt, "exact", False
        elif bpnet is not None:
            disparity, dense_gt, lidar = pseudo_disparity(bpnet, occ, occ_means=self.occ_means), "pseudo", False
        else:
            disparity, dense_gt, lidar = lidar_mod.sparse_disparity_map(uvd, h, w), "none", len(uvd) > 0
        item = {**images, "frame_id": fid, "sequence": seq.name, "disparity": disparity.astype(np.float32),
                "lidar_uvd": uvd.astype(np.float32), "condition": condition_or_unknown(attrs.get("condition", "")),
                "calibration": calibration, "exposure": exposure, "attrs": attrs,
                "source": "synthetic" if gt is not None else "real", "lidar": bool(lidar), "dense_gt": dense_gt}
        if self.densifier is not None:
            item["disparity_dense"] = lidar_mod.densify(item, self.densifier)
        return item
