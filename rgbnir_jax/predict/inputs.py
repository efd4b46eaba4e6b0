"""Where `rgbnir-stereo` reads its stereo pairs: image files or globs, a dataset folder, or video files.

Every source yields `Entry`s in order: the outputs' name, a fingerprint of the inputs, and the `Pair`, read on
demand (a rerun skips a complete pair without decoding it).  Names are each input's path relative to the
inputs' common folder (image files: the left file's, suffix dropped; dataset folders: `<sequence>/<frame>`;
videos: `<left stem>_<frame number>`); two inputs with one name are an error before anything is read.  A
fingerprint (`stat:<16 hex>`) digests each input file's path, size and modification and status-change times (a
video's frames add their number), as `eval.py` fingerprints a dataset's frames (`evaluation.frames`); where a
dataset's files are unknown it digests the pair's pixels and calibration (`sha256:<16 hex>`).
"""

from __future__ import annotations

import dataclasses
import glob
import hashlib
import json
import os
import pathlib
from typing import Callable, Iterator

import cv2
import numpy as np

from rgbnir_jax.data import DataError, open_dataset, read_png
from rgbnir_jax.evaluation.frames import frame_fingerprints, frame_paths

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm")


@dataclasses.dataclass
class Pair:
    """One stereo pair; `stem` is its outputs' name under `--out`, '/'-separated (subfolders mirrored)."""

    stem: str
    rgb_left: np.ndarray
    rgb_right: np.ndarray
    nir_left: np.ndarray | None = None
    nir_right: np.ndarray | None = None
    calibration: dict | None = None


@dataclasses.dataclass
class Entry:
    """One input pair before it is read: `stem`, `inputs` (the fingerprint) and `pair()`, which reads it once."""

    stem: str
    inputs: str
    read: Callable[[], Pair]
    _pair: Pair | None = None

    def pair(self) -> Pair:
        if self._pair is None:
            self._pair = self.read()
        return self._pair


def fingerprint(paths: list[pathlib.Path], extra: str = "") -> str:
    """`stat:<16 hex>` of the files' resolved paths, sizes and modification and status-change times (ns)."""
    lines = []
    for path in paths:
        st = os.stat(path)
        lines.append(f"{path.resolve()}\t{st.st_size}\t{st.st_mtime_ns}\t{st.st_ctime_ns}")
    return "stat:" + hashlib.sha256("\n".join(lines + [extra]).encode()).hexdigest()[:16]


def content_fingerprint(pair: Pair) -> str:
    """`sha256:<16 hex>` of the pair's views (shapes and bytes) and calibration."""
    h = hashlib.sha256()
    for image in (pair.rgb_left, pair.rgb_right, pair.nir_left, pair.nir_right):
        h.update(b"none" if image is None else f"{np.shape(image)}".encode() + np.ascontiguousarray(image).tobytes())
    h.update(json.dumps(pair.calibration, sort_keys=True, default=lambda v: np.asarray(v).tolist()).encode())
    return "sha256:" + h.hexdigest()[:16]


def read_image(path: pathlib.Path, *, gray: bool = False) -> np.ndarray:
    """(H, W, 3) RGB or (H, W, 1) uint8 from a PNG (checked for truncation) or any format OpenCV reads."""
    if path.suffix.lower() == ".png":
        return read_png(path, gray=gray)
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR)
    if image is None:
        raise DataError(f"{path}: cannot read image (missing, unreadable or not an image)")
    return image[..., None] if gray else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def expand(pattern: str | None, name: str) -> list[pathlib.Path]:
    """The files a path or glob names, sorted; ValueError naming the option when there are none."""
    if pattern is None:
        return []
    paths = sorted(pathlib.Path(p) for p in glob.glob(pattern)) if glob.has_magic(pattern) else [pathlib.Path(pattern)]
    if not paths or not all(p.is_file() for p in paths):
        raise ValueError(f"{name}: no such file: {pattern}")
    return paths


def relative_names(paths: list[pathlib.Path]) -> list[str]:
    """Each path relative to the paths' deepest common folder, without its suffix ('/'-separated): `g/a/left.png`
    and `g/b/left.png` become `a/left`, `b/left`."""
    resolved = [p.resolve() for p in paths]
    root = pathlib.Path(os.path.commonpath([str(p.parent) for p in resolved])) if resolved else pathlib.Path()
    return [p.relative_to(root).with_suffix("").as_posix() for p in resolved]


def check_unique(names: list[str], what: str) -> None:
    """ValueError before any work when two inputs would write the same outputs."""
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        key = name.lower()  # a case-insensitive file system would merge these too
        if key in seen:
            raise ValueError(f"{what} {seen[key] + 1} and {i + 1} would both write {name}.*; rename one "
                             "or run them into separate --out folders")
        seen[key] = i


def _check_sizes(pair: Pair) -> Pair:
    h, w = pair.rgb_left.shape[:2]
    for label, image in (("right", pair.rgb_right), ("NIR left", pair.nir_left), ("NIR right", pair.nir_right)):
        if image is not None and image.shape[:2] != (h, w):
            raise ValueError(f"{pair.stem}: the {label} image is {image.shape[1]}x{image.shape[0]}, the left "
                             f"{w}x{h}; the views must have one size")
    return pair


def _video_frames(path: pathlib.Path, gray: bool) -> Iterator[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise DataError(f"{path}: cannot open video")
    try:
        while True:
            ok, frame = capture.read()
            if not ok:
                return
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)[..., None] if gray else cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    finally:
        capture.release()


def file_pairs(left: str, right: str, nir_left: str | None = None, nir_right: str | None = None) -> Iterator[Entry]:
    """Entries of files or globs (matched in sorted order), or of two videos (frame by frame)."""
    lists = [expand(p, n) for p, n in ((left, "--left"), (right, "--right"), (nir_left, "--nir-left"),
                                      (nir_right, "--nir-right"))]
    if (nir_left is None) != (nir_right is None):
        raise ValueError("--nir-left and --nir-right go together: give both or neither")
    counts = {len(x) for x in lists if x}
    if len(counts) != 1:
        raise ValueError(f"--left, --right (and --nir-*) must name as many files each, got "
                         f"{[len(x) for x in lists if x]}")
    if lists[0][0].suffix.lower() in VIDEO_SUFFIXES:
        videos = [x[0] for x in lists if x]
        streams = [_video_frames(x[0], gray=i >= 2) if x else None for i, x in enumerate(lists)]
        for k, rl in enumerate(streams[0]):
            frames = [rl] + [next(s, None) if s is not None else None for s in streams[1:]]
            if frames[1] is None or (streams[2] is not None and (frames[2] is None or frames[3] is None)):
                raise ValueError(f"the videos differ in length: {left} has more than {k} frame{'s' * (k != 1)}, "
                                 "another not")
            pair = _check_sizes(Pair(f"{lists[0][0].stem}_{k:06d}", *frames))
            yield Entry(pair.stem, fingerprint(videos, f"frame {k}"), lambda pair=pair: pair)
        return
    names = relative_names(lists[0])
    check_unique(names, "--left files")
    for i, path in enumerate(lists[0]):
        files = [x[i] for x in lists if x]

        def read(i=i, path=path) -> Pair:
            nir = [read_image(x[i], gray=True) if x else None for x in lists[2:]]
            return _check_sizes(Pair(names[i], read_image(path), read_image(lists[1][i]), *nir))
        yield Entry(names[i], fingerprint(files), read)


def dataset_pairs(folder: str) -> Iterator[Entry]:
    """Entries of every frame of a dataset folder `open_dataset` reads (released layout, Middlebury, KITTI...)."""
    if not pathlib.Path(folder).is_dir():
        raise ValueError(f"--sequence: no such folder: {folder}")
    dataset = open_dataset(folder)
    names = frame_paths(dataset)
    if names is not None:
        check_unique(names, "--sequence frames")
    fingerprints = frame_fingerprints(dataset)
    seen: set[str] = set()

    def read(i: int) -> Pair:
        try:
            item = dataset[i]
        except (IndexError, TypeError, KeyError) as err:  # a malformed array in a frame's files
            raise DataError(f"{folder}: frame {names[i] if names else i} cannot be read ({type(err).__name__}: "
                            f"{err})") from err
        name = names[i] if names is not None else str(item["frame_id"])
        return Pair(name, item["rgb_left"], item["rgb_right"], item.get("nir_left"), item.get("nir_right"),
                    item.get("calibration"))

    for i in range(len(dataset)):
        if names is not None and fingerprints is not None:
            yield Entry(names[i], fingerprints[i], lambda i=i: read(i))
            continue
        pair = read(i)  # the name or the fingerprint needs the frame
        if names is None:
            check_unique([*seen, pair.stem], "--sequence frames")
            seen.add(pair.stem)
        yield Entry(pair.stem, content_fingerprint(pair), lambda pair=pair: pair)


def count(args) -> int | None:
    """How many pairs the inputs hold, when that is known without reading them (for the progress bar)."""
    if args.sequence:
        if not pathlib.Path(args.sequence).is_dir():
            raise ValueError(f"--sequence: no such folder: {args.sequence}")
        return len(open_dataset(args.sequence))
    paths = expand(args.left, "--left")
    if not paths or paths[0].suffix.lower() not in VIDEO_SUFFIXES:
        return len(paths)
    capture = cv2.VideoCapture(str(paths[0]))  # a video: the frame count its container declares, if any
    try:
        frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if capture.isOpened() else 0
    finally:
        capture.release()
    return frames if frames > 0 else None
