"""PFM (portable float map), the format of SceneFlow's disparity, material and object index.

Header: `PF` (3 channels) or `Pf` (1 channel), then `width height`, then a scale whose sign gives the byte
order (negative = little-endian, positive = big-endian); then float32 rows stored *bottom-up*.
"""

from __future__ import annotations

import os
import re

import numpy as np

from .errors import DataError

__all__ = ["read_pfm", "write_pfm"]

_DIMS = re.compile(rb"^\s*(\d+)\s+(\d+)\s*$")


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """Read a PFM file: (H, W) float32 for `Pf`, (H, W, 3) for `PF`, top row first, native byte order.

    Raises `DataError` naming the file for a bad header or a truncated body.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            kind = f.readline().strip()
            dims = f.readline()
            scale_line = f.readline()
            body = f.read()
    except OSError as e:
        raise DataError(f"{path}: cannot read PFM ({e})") from e
    if kind not in (b"PF", b"Pf"):
        raise DataError(f"{path}: bad PFM header {kind[:20]!r} (expected 'PF' or 'Pf')")
    match = _DIMS.match(dims)
    if not match:
        raise DataError(f"{path}: bad PFM dimensions line {dims[:40]!r}")
    width, height = int(match.group(1)), int(match.group(2))
    try:
        scale = float(scale_line)
    except ValueError as e:
        raise DataError(f"{path}: bad PFM scale line {scale_line[:40]!r}") from e
    if scale == 0 or width <= 0 or height <= 0:
        raise DataError(f"{path}: bad PFM header (size {width}x{height}, scale {scale})")
    channels = 3 if kind == b"PF" else 1
    count = width * height * channels
    if len(body) < 4 * count:
        raise DataError(f"{path}: truncated PFM, {len(body)} bytes of data for {width}x{height}x{channels}")
    dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
    data = np.frombuffer(body[: 4 * count], dtype=dtype).astype(np.float32)
    shape = (height, width, 3) if channels == 3 else (height, width)
    return np.ascontiguousarray(data.reshape(shape)[::-1])  # rows are stored bottom-up


def write_pfm(path: str | os.PathLike, data: np.ndarray, *, little_endian: bool = True) -> None:
    """Write (H, W) or (H, W, 3) float data as PFM (scale -1 little-endian or +1 big-endian)."""
    arr = np.asarray(data, dtype=np.float32)
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] != 3):
        raise ValueError(f"data must be (H, W) or (H, W, 3), got shape {arr.shape}")
    kind = b"PF" if arr.ndim == 3 else b"Pf"
    dtype = "<f4" if little_endian else ">f4"
    with open(path, "wb") as f:
        f.write(kind + b"\n" + f"{arr.shape[1]} {arr.shape[0]}\n".encode())
        f.write(b"-1.0\n" if little_endian else b"1.0\n")
        f.write(np.ascontiguousarray(arr[::-1]).astype(dtype).tobytes())
