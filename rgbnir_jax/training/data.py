"""Training data from a config: procedural scenes rendered in memory, dataset folders, and the fusion recipe's
schedule (synthetic first, then synthetic mixed with real LiDAR frames), fed through `make_pipeline`.

Every source follows `open_dataset`'s item contract.  Real LiDAR frames are tagged by prefixing their
`condition` with `lidar:` (the one per-item string the pipeline keeps), which `to_device_batch` turns into the
`lidar` flag that selects the LiDAR loss.
"""

from __future__ import annotations

import functools
import pathlib

import numpy as np

__all__ = ["ProceduralSource", "LidarTagged", "ScheduledSource", "build_source", "to_device_batch",
           "BATCH_KEYS", "check_paths"]

BATCH_KEYS = ("rgb_left", "rgb_right", "nir_left", "nir_right", "disparity", "valid", "fx", "baseline_m")
CONDITIONS = ("day", "night", "indoor", "dark-indoor")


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
        from acquisition.synthetic import procedural_scene

        i = int(i)
        scene = procedural_scene(self.seed * 100003 + i, self.height, self.width)
        condition = CONDITIONS[i % len(CONDITIONS)]
        if self.render:
            import jax
            from acquisition.synthetic import render_stereo

            out = render_stereo(jax.random.fold_in(jax.random.key(self.seed), i), scene, condition)
        else:
            lum = lambda x: np.round(x @ np.array([0.299, 0.587, 0.114]))[..., None].astype(np.uint8)
            out = {"rgb_left": scene["rgb_left"], "rgb_right": scene["rgb_right"],
                   "nir_left": lum(scene["rgb_left"]), "nir_right": lum(scene["rgb_right"])}
        K = scene["K"]
        return {k: out[k] for k in ("rgb_left", "rgb_right", "nir_left", "nir_right")} | {
            "frame_id": f"{i:06d}", "disparity": scene["disparity_left"], "condition": condition,
            "calibration": {"fx": float(K[0, 0]), "baseline_m": float(scene["baseline"]), "K_left": K}}


class LidarTagged:
    """A view of a dataset whose items are marked as LiDAR-supervised (`condition` -> `lidar:<condition>`)."""

    def __init__(self, dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i):
        item = dict(self.dataset[i])
        item["condition"] = f"lidar:{item.get('condition', 'unknown')}"
        return item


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


def _one(spec):
    """A dataset from a spec: {'kind': 'procedural', num_scenes, height, width, seed, render} or
    {'kind': 'folder', 'root': path, 'lidar': bool}."""
    if spec.kind == "procedural":
        return ProceduralSource(spec.num_scenes, spec.height, spec.width, seed=spec.seed, render=spec.render)
    if spec.kind == "folder":
        from rgbnir_jax.data import open_dataset

        ds = open_dataset(spec.root)
        return LidarTagged(ds) if spec.get("lidar", False) else ds
    raise ValueError(f"data source kind must be 'procedural' or 'folder', got {spec.kind!r}")


def build_source(data_cfg, *, num_items: int, seed: int):
    """The dataset the pipeline reads: `data.train` alone, or, when `data.mixed` lists sources, the
    `ScheduledSource` of `data.first_epochs` passes over `data.train` then the `data.mixed` mixture."""
    first = _one(data_cfg.train)
    mixed = data_cfg.get("mixed") or []
    if not mixed:
        return first, True
    sources = [_one(s) for s in mixed]
    weights = [s.get("weight", 1.0) for s in mixed]
    return ScheduledSource(first, sources, weights, first_epochs=data_cfg.first_epochs, length=num_items,
                           seed=seed), False


def check_paths(data_cfg) -> None:
    """Fail before any compilation when a dataset folder does not exist."""
    for spec in [data_cfg.train, *(data_cfg.get("mixed") or [])]:
        if spec.kind == "folder" and not pathlib.Path(spec.root).is_dir():
            raise FileNotFoundError(f"dataset folder {spec.root!r} does not exist (config.data)")


def to_device_batch(batch: dict) -> dict[str, np.ndarray]:
    """The arrays the step reads (see `rgbnir_jax.training.tasks`), `lidar` from the condition tags."""
    out = {k: np.asarray(batch[k]) for k in BATCH_KEYS}
    out["lidar"] = np.asarray([str(c).startswith("lidar:") for c in batch["condition"]], bool)
    return out
