"""The image sequences the structure-from-motion experiment reconstructs, and the inputs made from them.

A sequence is a dict: `condition`, `source` and `setup` (text), `names` (a file name per view), `rgb`
(N, H, W, 3) and `nir` (N, H, W, 1) uint8 left views, `K` (3, 3) intrinsics (px) and `true_centres` (name ->
(3,) true left-camera centre, metres) or None: `rendered_sequence` (the rig along
`acquisition.synthetic.camera_path.orbit_path` through one procedural scene) or `dataset_sequences` (the left
views of a released-layout folder or capture, one sequence per condition).  `INPUTS`: RGB, NIR, each classical
fusion and `learned` (HSVNet).
"""

from __future__ import annotations

from collections import defaultdict

import jax
import numpy as np

from acquisition.synthetic.camera_path import render_path
from rgbnir_jax.contract import UNKNOWN_CONDITION
from rgbnir_jax.data import open_dataset
from rgbnir_jax.fusion.classical import CLASSICAL_FUSIONS

__all__ = ["INPUTS", "rendered_sequence", "dataset_sequences", "make_inputs"]

INPUTS = ("rgb", "nir", *CLASSICAL_FUSIONS, "learned")


def _names(n: int) -> list[str]:
    return [f"{i:03d}.png" for i in range(n)]


def rendered_sequence(condition: str, *, views: int, height: int, width: int, seed: int = 3,
                      span_deg: float = 20.0) -> dict:
    """The rendered camera path of procedural scene `seed` under preset `condition` (see module doc)."""
    path = render_path(jax.random.key(seed), seed, height, width, condition, n_views=views, span_deg=span_deg)
    names = _names(views)
    length = float(np.sum(np.linalg.norm(np.diff(path["centres"], axis=0), axis=1)))
    setup = (f"procedural scene {seed}, {views} views {height} x {width} on a {span_deg:g} deg arc "
             f"of radius {path['target_depth']:.2f} m, path {length:.2f} m")
    return {"condition": condition, "source": "rendered", "setup": setup, "names": names,
            "rgb": np.stack([f["rgb_left"] for f in path["frames"]]),
            "nir": np.stack([f["nir_left"] for f in path["frames"]]),
            "K": path["K"], "true_centres": dict(zip(names, path["centres"]))}


def dataset_sequences(root, *, max_frames: int | None = None, stride: int = 1) -> list[dict]:
    """One sequence per condition of the dataset at `root` (its left views, every `stride`-th frame, at most
    `max_frames` per condition).  Raises ValueError when it holds no frame with NIR."""
    if int(stride) < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    dataset = open_dataset(root)
    groups: dict = defaultdict(list)
    for index in range(0, len(dataset), int(stride)):
        item = dataset[index]
        if "nir_left" not in item:
            raise ValueError(f"data {root} has no NIR views (frame {item.get('frame_id')!r})")
        group = groups[item.get("condition", UNKNOWN_CONDITION)]
        if max_frames is None or len(group) < int(max_frames):
            group.append(item)
    if not groups:
        raise ValueError(f"data {root} holds no frames")
    sequences = []
    for condition, items in groups.items():
        K = np.asarray(items[0]["calibration"]["K_left"], np.float64)
        names = _names(len(items))
        first, last = items[0]["frame_id"], items[-1]["frame_id"]
        sequences.append({
            "condition": condition, "source": str(root), "names": names,
            "setup": f"{len(items)} frames {first} .. {last}, every {stride}", "true_centres": None, "K": K,
            "rgb": np.stack([np.asarray(i["rgb_left"], np.uint8) for i in items]),
            "nir": np.stack([np.asarray(i["nir_left"], np.uint8).reshape(i["rgb_left"].shape[:2] + (1,))
                             for i in items])})
    return sequences


def make_inputs(sequence: dict, inputs, fusion_model=None) -> dict:
    """input name -> (N, H, W, C) uint8 images of `sequence` (C = 3, or 1 for `nir`); `fusion_model`: the
    `ImageFusionModel` that `learned` needs."""
    bad = [name for name in inputs if name not in INPUTS]
    if bad:
        raise ValueError(f"inputs must be among {INPUTS}, got {bad}")
    rgb, nir = sequence["rgb"], sequence["nir"]
    out = {}
    for name in inputs:
        if name == "rgb":
            out[name] = rgb
        elif name == "nir":
            out[name] = nir
        elif name == "learned":
            if fusion_model is None:
                raise ValueError("inputs has 'learned' but no image-fusion model was loaded (--weights)")
            fused = [np.asarray(fusion_model.fuse(rgb[i:i + 1], nir[i:i + 1]))[0] for i in range(len(rgb))]
            out[name] = np.clip(np.round(np.stack(fused)), 0, 255).astype(np.uint8)
        else:
            fused = np.asarray(CLASSICAL_FUSIONS[name](rgb, nir))
            out[name] = np.clip(np.round(fused), 0, 255).astype(np.uint8)
    return out
