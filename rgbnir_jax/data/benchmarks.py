"""Readers for the standard RGB stereo benchmarks: Middlebury 2014, ETH3D two-view, KITTI 2012 / 2015.

They are RGB only: items carry `rgb_left`, `rgb_right` (H, W, 3) uint8 and no NIR, a left `disparity`
(H, W) float32 in pixels (NaN where unknown), `mask_nocc` (H, W) bool (the non-occluded pixels, where the
benchmark gives them), `benchmark` (its name, which selects the metric), `condition` "unknown" and a
`calibration` with `fx` (px), `baseline_m`, `K_left`, `K_right` and `doffs` (px, the x-offset of the right
principal point from the left one, cx1 - cx0).  The formats, as the benchmarks document them and as RAFT-Stereo's `core/stereo_datasets.py` reads
them:

- Middlebury 2014 (MiddEval3) and ETH3D two-view share one scene layout: `im0.png`, `im1.png`, `disp0GT.pfm`
  (inf where unknown), `mask0nocc.png` (255 non-occluded; Middlebury 128 occluded, 0 unknown) and
  `calib.txt` with `cam0=[f 0 cx; 0 f cy; 0 0 1]`, `cam1=[...]`, `doffs` (cx1 - cx0, px) and `baseline`
  (mm), plus `ndisp` (the disparity search range), `vmin`/`vmax`, `dyavg`/`dymax` in both.  Which of the two
  a scene is comes from its path (a folder named like `eth3d*` or `middlebury*` / `MiddEval3`, or ETH3D's
  scene names such as `delivery_area_1l`), else from `doffs`: ETH3D's rectified pairs share one principal
  point (`doffs=0`), Middlebury 2014's never do.  `open_dataset(root, format="eth3d")` forces ETH3D.
- KITTI 2015: `image_2/`, `image_3/` (`NNNNNN_10.png`), `disp_occ_0/` (uint16 / 256, 0 invalid), calibration
  `calib_cam_to_cam/NNNNNN.txt` (`P_rect_02`, `P_rect_03`); KITTI 2012: `colored_0/`, `colored_1/`,
  `disp_occ/`, `calib/NNNNNN.txt` (`P2`, `P3`).  A single `calib_cam_to_cam.txt` at the root serves every
  frame.  Baseline = (P2[0, 3] - P3[0, 3]) / fx.

Depth from disparity with the principal-point offset, Middlebury's convention: Z = fx * B / (d + doffs).
"""

from __future__ import annotations

import pathlib
import re

import cv2
import numpy as np

from .errors import DataError
from .images import read_png
from .pfm import read_pfm

__all__ = ["MIDDLEBURY_FORMAT_FILES", "find_middlebury_scenes", "find_kitti_root", "MiddleburyDataset",
           "KittiDataset", "middlebury_or_eth3d", "read_middlebury_calib", "read_kitti_calib"]

MIDDLEBURY_FORMAT_FILES = ("im0.png", "im1.png", "calib.txt")
KITTI_LAYOUTS = {  # name: (left, right, disparity, per-frame calibration folder, P keys)
    "kitti2015": ("image_2", "image_3", "disp_occ_0", "calib_cam_to_cam", ("P_rect_02", "P_rect_03")),
    "kitti2012": ("colored_0", "colored_1", "disp_occ", "calib", ("P2", "P3")),
}


def _matrix(text: str) -> np.ndarray:
    return np.array([[float(v) for v in row.split()] for row in text.strip("[] ").split(";")])


def read_middlebury_calib(path) -> dict:
    """`calib.txt` of Middlebury 2014 / ETH3D -> {"cam0", "cam1" 3x3, "doffs", "baseline" (mm), ...}."""
    out = {}
    try:
        lines = pathlib.Path(path).read_text().splitlines()
    except OSError as e:
        raise DataError(f"{path}: cannot read calibration ({e})") from e
    for line in lines:
        if "=" not in line:
            continue
        key, value = (s.strip() for s in line.split("=", 1))
        try:
            out[key] = _matrix(value) if value.startswith("[") else float(value)
        except ValueError as e:
            raise DataError(f"{path}: bad value for {key!r}: {value!r}") from e
    for key in ("cam0", "cam1", "baseline"):
        if key not in out:
            raise DataError(f"{path}: calibration has no {key!r}")
    return out


def find_middlebury_scenes(root) -> list[pathlib.Path]:
    """Scene folders at or below `root` with im0.png, im1.png and calib.txt, sorted."""
    root = pathlib.Path(root)
    return sorted(p.parent for p in root.rglob("calib.txt") if all((p.parent / f).exists()
                                                                    for f in MIDDLEBURY_FORMAT_FILES))


def _calibration(K0: np.ndarray, K1: np.ndarray, baseline_m: float) -> dict:
    return {"fx": float(K0[0, 0]), "baseline_m": float(baseline_m), "K_left": K0, "K_right": K1,
            "doffs": float(K1[0, 2] - K0[0, 2])}


ETH3D_SCENE = re.compile(r"_\d+[ls]$")  # delivery_area_1l, facade_1s, ...
BENCHMARKS = ("middlebury", "eth3d")


def middlebury_or_eth3d(scene: pathlib.Path, calib: dict) -> str:
    """"eth3d" or "middlebury" for a scene folder of that shared layout (see the module doc)."""
    parts = [p.lower() for p in scene.resolve().parts]
    if any(p.startswith("eth3d") for p in parts) or ETH3D_SCENE.search(scene.name):
        return "eth3d"
    if any(p.startswith(("middlebury", "middeval")) for p in parts):
        return "middlebury"
    return "eth3d" if calib.get("doffs", 0.0) == 0.0 else "middlebury"


class MiddleburyDataset:
    """Middlebury 2014 or ETH3D two-view scenes at or below `root` (see the module doc).

    `benchmark`: "middlebury" or "eth3d" for every scene, or None (default) to tell each scene's from its path
    and calibration (`middlebury_or_eth3d`); the attribute is the folder's benchmark (None if it mixes both).
    """

    has_nir = False

    def __init__(self, root, benchmark: str | None = None):
        if benchmark not in (None, *BENCHMARKS):
            raise ValueError(f"benchmark must be one of {BENCHMARKS} or None, got {benchmark!r}")
        self.root = pathlib.Path(root)
        self.scenes = find_middlebury_scenes(self.root)
        if not self.scenes:
            raise DataError(f"{self.root}: no scene folders with {', '.join(MIDDLEBURY_FORMAT_FILES)}")
        if benchmark is None:  # one name for the folder when its scenes agree (a mixed folder keeps None)
            kinds = {middlebury_or_eth3d(scene, read_middlebury_calib(scene / "calib.txt")) for scene in self.scenes}
            benchmark = kinds.pop() if len(kinds) == 1 else None
        self.benchmark = benchmark

    def __len__(self) -> int:
        return len(self.scenes)

    def __getitem__(self, index: int) -> dict:
        scene = self.scenes[index]
        calib = read_middlebury_calib(scene / "calib.txt")
        left, right = read_png(scene / "im0.png"), read_png(scene / "im1.png")
        if left.shape != right.shape:
            raise DataError(f"{scene}: im0.png {left.shape} and im1.png {right.shape} differ in size")
        h, w = left.shape[:2]
        disparity = np.full((h, w), np.nan, np.float32)
        if (scene / "disp0GT.pfm").exists():
            disparity = read_pfm(scene / "disp0GT.pfm").astype(np.float32)
            disparity[~np.isfinite(disparity) | (disparity <= 0)] = np.nan
        mask = None
        if (scene / "mask0nocc.png").exists():
            mask = cv2.imread(str(scene / "mask0nocc.png"), cv2.IMREAD_GRAYSCALE) == 255
        for name, array in (("disp0GT.pfm", disparity), ("mask0nocc.png", mask)):
            if array is not None and array.shape != (h, w):
                raise DataError(f"{scene / name}: shape {array.shape} differs from the images' {(h, w)}")
        benchmark = self.benchmark or middlebury_or_eth3d(scene, calib)
        item = {"rgb_left": left, "rgb_right": right, "frame_id": scene.name, "disparity": disparity,
                "condition": "unknown", "benchmark": benchmark,
                "calibration": _calibration(calib["cam0"], calib["cam1"], calib["baseline"] / 1000.0)}
        for key in ("doffs", "ndisp"):
            if key in calib:
                item["calibration"][key] = float(calib[key])
        if mask is not None:
            item["mask_nocc"] = mask
        return item


def read_kitti_calib(path, keys: tuple[str, str]) -> tuple[np.ndarray, np.ndarray, float]:
    """(K_left, K_right, baseline in metres) from the two rectified projection matrices of a KITTI file."""
    found = {}
    try:
        for line in pathlib.Path(path).read_text().splitlines():
            name, _, values = line.partition(":")
            if name.strip() in keys:
                found[name.strip()] = np.array([float(v) for v in values.split()]).reshape(3, 4)
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: cannot read KITTI calibration ({e})") from e
    if set(found) != set(keys):
        raise DataError(f"{path}: calibration lacks {sorted(set(keys) - set(found))}")
    p_left, p_right = found[keys[0]], found[keys[1]]
    fx = p_left[0, 0]
    return p_left[:, :3], p_right[:, :3], float((p_left[0, 3] - p_right[0, 3]) / fx)


def find_kitti_root(root) -> tuple[pathlib.Path, str] | None:
    """(folder, "kitti2015" | "kitti2012") for a KITTI training/testing folder at or one level below `root`."""
    root = pathlib.Path(root)
    for folder in (root, *sorted(p for p in root.iterdir() if p.is_dir())) if root.is_dir() else ():
        for name, (left, right, *_rest) in KITTI_LAYOUTS.items():
            if (folder / left).is_dir() and (folder / right).is_dir():
                return folder, name
    return None


class KittiDataset:
    """KITTI 2012 / 2015 frames (`*_10.png`, the frames with ground truth) of a training or testing folder."""

    has_nir = False

    def __init__(self, root):
        found = find_kitti_root(root)
        if found is None:
            raise DataError(f"{root}: no KITTI layout (image_2/image_3 or colored_0/colored_1)")
        self.root, self.benchmark = found
        self.left_dir, self.right_dir, self.disp_dir, self.calib_dir, self.keys = KITTI_LAYOUTS[self.benchmark]
        self.frames = sorted(p.name for p in (self.root / self.left_dir).glob("*_10.png"))
        if not self.frames:
            raise DataError(f"{self.root / self.left_dir}: no *_10.png frames")

    def __len__(self) -> int:
        return len(self.frames)

    def _calib_path(self, name: str) -> pathlib.Path:
        per_frame = self.root / self.calib_dir / (re.sub(r"_10\.png$", "", name) + ".txt")
        return per_frame if per_frame.exists() else self.root / "calib_cam_to_cam.txt"

    def __getitem__(self, index: int) -> dict:
        name = self.frames[index]
        left = read_png(self.root / self.left_dir / name)
        right = read_png(self.root / self.right_dir / name)
        if left.shape != right.shape:
            raise DataError(f"{self.root}: {name}: left {left.shape} and right {right.shape} differ in size")
        disparity = np.full(left.shape[:2], np.nan, np.float32)
        disp_path = self.root / self.disp_dir / name
        if disp_path.exists():
            raw = cv2.imread(str(disp_path), cv2.IMREAD_ANYDEPTH)
            if raw is None or raw.dtype != np.uint16 or raw.shape != left.shape[:2]:
                raise DataError(f"{disp_path}: expected a 16-bit PNG of the image's size")
            disparity = np.where(raw > 0, raw.astype(np.float32) / 256.0, np.nan).astype(np.float32)
        K0, K1, baseline = read_kitti_calib(self._calib_path(name), self.keys)
        return {"rgb_left": left, "rgb_right": right, "frame_id": name[:-4], "disparity": disparity,
                "condition": "unknown", "benchmark": self.benchmark, "calibration": _calibration(K0, K1, baseline)}
