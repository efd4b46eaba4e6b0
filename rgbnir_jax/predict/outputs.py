"""What `rgbnir-stereo` writes per input: the disparity as `.npy`, `.pfm`, a 16-bit PNG, a colour-mapped PNG and,
with a calibration, a `.ply` point cloud.

Each file is written under a temporary name beside its own (`.<name>.partial`), synced, and renamed over it
(`files.atomic.write_atomically`), so a file with an output's name is always complete; a killed run's
`.partial` file is replaced by the rerun."""

from __future__ import annotations

import io
import pathlib

import cv2
import numpy as np

from rgbnir_jax.data import write_pfm
from rgbnir_jax.evaluation.display import disparity_range
from rgbnir_jax.files.atomic import write_atomically

__all__ = ["write_outputs", "output_paths", "disparity_png16", "png16_losses", "colour_map", "point_cloud",
           "SUFFIXES"]

SUFFIXES = (".npy", ".pfm", "_disp16.png", "_colour.png", ".ply")  # one pair's outputs: <stem><suffix>


def disparity_png16(disparity: np.ndarray) -> np.ndarray:
    """KITTI's convention: (H, W) uint16 = round(disparity * 256), saturated at 65535 (255.996 px); 0 (invalid)
    where that rounds to 0 or below: negative or non-finite values and those up to 1/512 px."""
    d = np.asarray(disparity, np.float64)
    return np.clip(np.round(np.where(np.isfinite(d), d, 0.0) * 256.0), 0, 65535).astype(np.uint16)


def png16_losses(disparity: np.ndarray, png16: np.ndarray | None = None) -> dict[str, int]:
    """What `disparity_png16` (or the `png16` it gave) cannot keep, in pixels: `zeros` (every 0 = invalid it
    holds) and `saturated` (values beyond 65535.5 / 256 = 255.998 px, written as 65535)."""
    d = np.asarray(disparity, np.float64)
    png16 = disparity_png16(d) if png16 is None else png16
    return {"zeros": int(np.count_nonzero(png16 == 0)),
            "saturated": int(np.count_nonzero(np.isfinite(d) & (np.round(d * 256.0) > 65535)))}


def colour_map(disparity: np.ndarray, ground_truth: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 BGR: OpenCV's turbo map of the (H, W) disparity over `evaluation.display.disparity_range`;
    black where the disparity is not finite."""
    d = np.asarray(disparity, np.float32)
    lo, hi = disparity_range(d, ground_truth=ground_truth)
    scaled = np.clip((np.nan_to_num(d, nan=lo, posinf=hi, neginf=lo) - lo) / (hi - lo), 0, 1)
    image = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    image[~np.isfinite(d)] = 0
    return image


def point_cloud(disparity: np.ndarray, rgb: np.ndarray, calibration: dict, *, max_depth_m: float = 100.0):
    """(M, 3) float32 points (metres, left camera frame) and (M, 3) uint8 colours of the pixels with depth.

    Z = fx B / (d + doffs) (doffs = cx_right - cx_left, 0 for a rectified pair with one principal point),
    X = (u - cx) Z / fx, Y = (v - cy) Z / fy.  Pixels with d + doffs <= 0 or Z > `max_depth_m` are dropped.
    """
    K = np.asarray(calibration["K_left"], np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    d = np.asarray(disparity, np.float64) + float(calibration.get("doffs", 0.0))
    v, u = np.nonzero(np.isfinite(d) & (d > 0))
    z = fx * float(calibration["baseline_m"]) / d[v, u]
    keep = z <= max_depth_m
    u, v, z = u[keep], v[keep], z[keep]
    points = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=1).astype(np.float32)
    return points, np.asarray(rgb)[v, u].astype(np.uint8)


def _ply_bytes(points: np.ndarray, colours: np.ndarray) -> bytes:
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(points)}\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    rows = np.empty(len(points), dtype=[("xyz", "<f4", 3), ("rgb", "u1", 3)])
    rows["xyz"], rows["rgb"] = points, colours
    return header.encode() + rows.tobytes()


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def _png_bytes(path: pathlib.Path, image: np.ndarray) -> bytes:
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {path} as PNG")
    return encoded.tobytes()


def output_paths(out: pathlib.Path, stem: str) -> list[pathlib.Path]:
    """Every file a pair named `stem` may write under `out` (`SUFFIXES`; the `.ply` only with a calibration)."""
    base = pathlib.Path(out) / stem
    return [base.with_name(base.name + suffix) for suffix in SUFFIXES]


def write_outputs(out: pathlib.Path, stem: str, disparity: np.ndarray, rgb_left: np.ndarray,
                  calibration: dict | None) -> tuple[list[pathlib.Path], dict[str, int]]:
    """Write every output of one input pair under `out` as `<stem><suffix>` (`stem` may hold subfolders), each
    file complete or absent.  Returns the paths written and what the lossy outputs left out, in pixels:
    `negative` (raw predictions below 0, kept in `.npy` / `.pfm`), `png16_zeros` / `png16_saturated`
    (`png16_losses`) and `ply_dropped` (pixels without a valid depth; 0 without a point cloud)."""
    npy, pfm, png16_path, colour_path, ply = output_paths(out, stem)
    npy.parent.mkdir(parents=True, exist_ok=True)
    disparity = np.asarray(disparity, np.float32)
    png16 = disparity_png16(disparity)
    files = {pfm: lambda temp: write_pfm(temp, disparity), npy: _npy_bytes(disparity),
             png16_path: _png_bytes(png16_path, png16),
             colour_path: _png_bytes(colour_path, colour_map(disparity))}
    losses = png16_losses(disparity, png16)
    counts = {"negative": int(np.count_nonzero(disparity < 0)), "png16_zeros": losses["zeros"],
              "png16_saturated": losses["saturated"], "ply_dropped": 0}
    if calibration is not None and "K_left" in calibration and calibration.get("baseline_m"):
        points, colours = point_cloud(disparity, rgb_left, calibration)
        files[ply] = _ply_bytes(points, colours)
        counts["ply_dropped"] = int(disparity.size - len(points))
    for path, data in files.items():
        write_atomically(path, data, temp=path.with_name(f".{path.name}.partial"))
    return [npy, pfm, png16_path, colour_path] + ([ply] if ply in files else []), counts
