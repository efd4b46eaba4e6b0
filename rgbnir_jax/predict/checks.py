"""The warnings `rgbnir-stereo` prints before trusting a result: the demo weights, and views that look swapped.

`demo_weights_warning` is the one line said when `--model` / `--fusion-model` fall back on the committed demo
weights, worded like `eval.py`'s size caveat (`evaluation.checkpoints.size_caveat`).

`swap_evidence`: in a rectified pair the left view's content sits at disparities d >= 0 (x_right = x_left - d),
so swapped views put it at negative ones.  OpenCV's SGBM searches d in [-D, D) on grey images downsampled to at
most `MAX_WIDTH` columns, once in the given order and once with the views exchanged; confident matches at
d < -1 in the first run and d > 1 in the second say "swapped", the opposite ones "as given".  Both orders cancel
the matcher's own bias on images it cannot match; near-zero disparities count for neither; NIR views add theirs.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib

import cv2
import numpy as np

from rgbnir_jax.evaluation.checkpoints import is_demo, training_record

MAX_WIDTH = 256  # the check's downsampled width in pixels
MIN_SHARE = 0.2  # the swapped evidence must cover this share of the pixels searched ...
MIN_RATIO = 4.0  # ... and outweigh the evidence for the given order this many times

_NAMES = {"raft_stereo": "RAFT-Stereo", "feature_fusion": "feature-fusion", "image_fusion": "HSVNet"}


def demo_weights_warning(method: str, demo: dict[str, str]) -> str:
    """One line for `--method method` running demo weights (`demo`: {flag: path} of those used; "" if none): what
    they were trained on, that they are not the paper's, and the ways out (released weights, `--method sgbm`)."""
    demo = {flag: path for flag, path in demo.items() if path and is_demo(path)}
    if not demo:
        return ""
    names = [_NAMES.get(pathlib.Path(p).stem, pathlib.Path(p).stem) for p in demo.values()]
    size = next((training_record(p).get("frame_size") for p in demo.values() if training_record(p)), None)
    at = f" at {size[0]} x {size[1]}" if size else ""
    where = ", ".join(_shown(p) for p in demo.values())
    return (f"warning: --method {method} runs the project's demo {' and '.join(names)} weights ({where}): "
            f"trained here on synthetic renders{at}, not the paper's weights; results on real images can be "
            f"poor: pass released weights with {' / '.join(demo)} (README: Weights) or use --method sgbm")


def _shown(path: str) -> str:
    """`path` relative to the current folder when it lies under it, else as it is."""
    relative = os.path.relpath(pathlib.Path(path).resolve())
    return path if relative.startswith("..") else relative


@dataclasses.dataclass(frozen=True)
class SwapEvidence:
    """Shares of the searched pixels whose confident matches say the views are swapped / as given."""

    swapped: float
    as_given: float

    @property
    def looks_swapped(self) -> bool:
        return self.swapped >= MIN_SHARE and self.swapped >= MIN_RATIO * self.as_given


def _grey(image: np.ndarray) -> np.ndarray:
    image = np.ascontiguousarray(np.clip(np.asarray(image), 0, 255).astype(np.uint8))
    if image.ndim == 2:
        return image
    return image[..., 0] if image.shape[-1] == 1 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def _signed_matches(reference: np.ndarray, other: np.ndarray) -> tuple[int, int, int]:
    """(pixels matched at d < -1, at d > 1, pixels searched) by SGBM over d in [-D, D) on (H, W) uint8 views (D
    a fifth of the width in steps of 16, at most a third; border columns and range-end matches left out)."""
    h, w = reference.shape
    d = 16 * max(1, min(int(np.ceil(w / 5 / 16)), (w // 3) // 16))
    block = 5
    matcher = cv2.StereoSGBM_create(minDisparity=-d, numDisparities=2 * d, blockSize=block, P1=8 * block ** 2,
                                    P2=32 * block ** 2, disp12MaxDiff=1, uniquenessRatio=15, speckleWindowSize=50,
                                    speckleRange=2)
    pad = ((0, 0), (d, d))
    raw = matcher.compute(np.pad(reference, pad, mode="edge"), np.pad(other, pad, mode="edge"))
    raw = raw[:, d:d + w].astype(np.float32) / 16.0  # fixed point, 4 bits; invalid: below -d
    inner = raw[:, d:w - d] if w > 2 * d + 8 else raw
    confident = (inner > -d + 1) & (inner < d - 1)
    return int(np.count_nonzero(confident & (inner < -1))), int(np.count_nonzero(confident & (inner > 1))), \
        int(inner.size)


def swap_evidence(views: list[tuple[np.ndarray, np.ndarray]]) -> SwapEvidence | None:
    """The evidence of (left, right) view pairs ((H, W, 3) RGB or (H, W, 1) NIR, 0..255; those of one stereo
    pair) that left and right are exchanged (module doc); None when the views are under 32 px wide."""
    swapped = as_given = searched = 0
    for left, right in views:
        grey = [_grey(left), _grey(right)]
        h, w = grey[0].shape
        factor = max(1, int(np.ceil(w / MAX_WIDTH)))
        if factor > 1:
            grey = [cv2.resize(g, (w // factor, max(1, h // factor)), interpolation=cv2.INTER_AREA) for g in grey]
        if grey[0].shape[1] < 32:
            return None
        neg, pos, n = _signed_matches(grey[0], grey[1])
        neg_swapped, pos_swapped, _ = _signed_matches(grey[1], grey[0])
        swapped += neg + pos_swapped
        as_given += pos + neg_swapped
        searched += 2 * n
    return SwapEvidence(swapped / searched, as_given / searched) if searched else None


def swapped_views_warning(stem: str, views: list[tuple[np.ndarray, np.ndarray]], left: str) -> str:
    """One line when the views of pair `stem` look swapped (`swap_evidence`), else ""; `left` names where the
    left view came from (e.g. "--left")."""
    evidence = swap_evidence(views)
    if evidence is None or not evidence.looks_swapped:
        return ""
    return (f"warning: {stem}: the left and right views look swapped ({evidence.swapped:.0%} of the pixels checked "
            f"match at negative disparities, {evidence.as_given:.0%} at positive ones); check that {left} is the "
            "left camera's view: the disparities of swapped views are wrong")
