"""Training data from a config: procedural scenes rendered in memory, dataset folders, and the fusion recipe's
schedule (synthetic first, then synthetic mixed with real LiDAR frames), fed through `make_pipeline`.

Every source follows `open_dataset`'s item contract, whose `lidar` field (set by the reader for frames
supervised by their LiDAR points, or for every frame by a folder source with `lidar=True`) the pipeline keeps
and the step reads to choose the LiDAR loss for those rows; frames with BPNet pseudo ground truth
(`supervision="pseudo"`) come with `lidar=False` and a dense, masked `disparity` for the sequence loss.
"""

from __future__ import annotations

import functools

import jax
import numpy as np

from acquisition.synthetic import procedural_scene, render_stereo
from rgbnir_jax.contract import CLEAN_KEYS, CONDITIONS, IMAGE_KEYS
from rgbnir_jax.data import detect_format, open_dataset

__all__ = ["ProceduralSource", "LidarSupervised", "ScheduledSource", "build_source", "to_device_batch",
           "BATCH_KEYS"]

BATCH_KEYS = (*IMAGE_KEYS, *CLEAN_KEYS, "disparity", "valid", "fx", "baseline_m", "lidar")


class ProceduralSource:
    """`num_scenes` procedural stereo scenes (exact dense disparity), rendered to RGB-NIR under the four
    lighting conditions in turn (`render=False`: NIR is the albedo's luminance, much faster).  Items are
    made on first use and cached; the same seed gives the same items."""

    def __init__(self, num_scenes: int, height: int, width: int, *, seed: int = 0, render: bool = True):
        if num_scenes < 1:
            raise ValueError(f"num_scenes must be positive, got {num_scenes}")
        self.num_scenes, self.height, self.width, self.seed, self.render = num_scenes, height, width, seed, render

    def __len__(self) -> int:
        return self.num_scenes

    @functools.lru_cache(maxsize=4096)
    def __getitem__(self, i: int) -> dict:
        i = int(i)
        scene = procedural_scene(self.seed * 100003 + i, self.height, self.width)
        condition = CONDITIONS[i % len(CONDITIONS)]
        if self.render:
            out = render_stereo(jax.random.fold_in(jax.random.key(self.seed), i), scene, condition)
        else:
            lum = lambda x: np.round(x @ np.array([0.299, 0.587, 0.114]))[..., None].astype(np.uint8)
            out = {"rgb_left": scene["rgb_left"], "rgb_right": scene["rgb_right"],
                   "nir_left": lum(scene["rgb_left"]), "nir_right": lum(scene["rgb_right"])}
        K = scene["K"]
        return {k: out[k] for k in IMAGE_KEYS} | {
            "rgb_left_clean": scene["rgb_left"], "rgb_right_clean": scene["rgb_right"],
            "frame_id": f"{i:06d}", "disparity": scene["disparity_left"], "condition": condition,
            "dense_gt": "exact", "lidar": False,
            "calibration": {"fx": float(K[0, 0]), "baseline_m": float(scene["baseline"]), "K_left": K}}


class LidarSupervised:
    """A view of a dataset whose items are supervised by their LiDAR points (`item["lidar"] = True`)."""

    def __init__(self, dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i):
        return {**self.dataset[i], "lidar": True}


class ScheduledSource:
    """`first_epochs` shuffled passes over `first`, then an endless-enough mixture drawing from `mixed`
    (a list of datasets) with probabilities `weights`; every index maps to one (source, item) from `seed`
    alone, so the order is deterministic and resumable.  `length` bounds the total number of items."""

    def __init__(self, first, mixed, weights, *, first_epochs: int, length: int, seed: int):
        self.first, self.mixed, self.first_epochs = first, list(mixed), int(first_epochs)
        w = np.asarray(weights, np.float64)
        if len(w) != len(self.mixed) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(f"weights {weights} must be non-negative, one per mixed source")
        self.cum = np.cumsum(w / w.sum())
        self.seed, self.length = int(seed), int(length)
        self.n_first = len(first) * self.first_epochs

    def __len__(self) -> int:
        return max(self.length, self.n_first + 1)

    def __getitem__(self, i: int):
        i = int(i)
        if i < self.n_first:
            epoch, j = divmod(i, len(self.first))
            perm = np.random.default_rng([self.seed, epoch]).permutation(len(self.first))
            return self.first[int(perm[j])]
        rng = np.random.default_rng([self.seed, 1 << 20, i])
        src = self.mixed[int(np.searchsorted(self.cum, rng.random(), side="right").clip(0, len(self.mixed) - 1))]
        return src[int(rng.integers(len(src)))]


def _folder_options(spec) -> dict:
    """`open_dataset` options of a folder spec: `supervision` and `lidar_to_camera` (released layout only)."""
    options = {"supervision": spec.get("supervision", "lidar")}
    if spec.get("lidar_to_camera"):
        options["lidar_to_camera"] = spec.lidar_to_camera
    if detect_format(spec.root) == "released":
        return options
    if options != {"supervision": "lidar"}:
        raise ValueError(f"{spec.root}: supervision / lidar_to_camera apply to the released layout only, "
                         f"got {options}")
    return {}


def _one(spec):
    """A dataset from a spec: {'kind': 'procedural', num_scenes, height, width, seed, render} or
    {'kind': 'folder', 'root': path, 'supervision': 'lidar' | 'pseudo', 'lidar': bool, 'lidar_to_camera'}."""
    if spec.kind == "procedural":
        return ProceduralSource(spec.num_scenes, spec.height, spec.width, seed=spec.seed, render=spec.render)
    if spec.kind == "folder":
        ds = open_dataset(spec.root, **_folder_options(spec))
        return LidarSupervised(ds) if spec.lidar else ds
    raise ValueError(f"data source kind must be 'procedural' or 'folder', got {spec.kind!r}")


def build_source(data_cfg, *, num_items: int, seed: int):
    """The dataset the pipeline reads: `data.train` alone, or, when `data.mixed` lists sources, the
    `ScheduledSource` of `data.first_epochs` passes over `data.train` then the `data.mixed` mixture."""
    first = _one(data_cfg.train)
    mixed = data_cfg.get("mixed") or []
    if not mixed:
        return first, True
    sources = [_one(s) for s in mixed]
    weights = [s.weight for s in mixed]
    return ScheduledSource(first, sources, weights, first_epochs=data_cfg.first_epochs, length=num_items,
                           seed=seed), False


def pipeline_options(data_cfg) -> dict:
    """The augmentation keywords of `make_pipeline` that `data_cfg` asks for (what the trainer passes)."""
    return {"augment": bool(data_cfg.augment), "disparity_shift": bool(data_cfg.disparity_shift),
            "vertical_crop_resize": bool(data_cfg.vertical_crop_resize)}


def describe_pipeline(data_cfg) -> list[str]:
    """The training pipeline's steps in order, one line each (what `train.py --check` prints)."""
    opts = pipeline_options(data_cfg)
    steps = ["source: " + ", ".join(_describe_source(s) for s in [data_cfg.train, *(data_cfg.get("mixed") or [])])]
    steps.append("shuffle" if data_cfg.shuffle else "in order")
    if opts["disparity_shift"]:
        steps.append("disparity shift, 8-16 px (the release's inputs_disparity_shift)")
    if opts["vertical_crop_resize"]:
        steps.append("vertical crop-resize, top 360 rows stretched (the release's, for Driving)")
    steps.append(f"random crop {tuple(data_cfg.crop)}")
    if opts["augment"]:
        steps.append("vertical flip, per-modality brightness/contrast/gamma jitter (this project's; not the paper's)")
    return steps


def _describe_source(spec) -> str:
    if spec.kind == "procedural":
        return f"procedural scenes ({spec.num_scenes}, {spec.height} x {spec.width}, one render per scene and lighting)"
    return f"folder {spec.root}"


def to_device_batch(batch: dict) -> dict[str, np.ndarray]:
    """The arrays the step reads (see `rgbnir_jax.training.tasks`)."""
    return {k: np.asarray(batch[k]) for k in BATCH_KEYS}
