"""Training data from a config: procedural scenes rendered in memory, dataset folders, and the fusion recipe's
schedule (synthetic first, then synthetic mixed with real LiDAR frames), fed through `make_pipeline`
(`make_training_pipeline(config)`).

Synthetic frames rendered on the fly (SceneFlow folders, procedural scenes) follow `data.render`
(`rgbnir_jax.data.renders`): a fresh render per epoch (the paper's dynamic augmentation) or the release's fixed
set of `data.renders_per_frame` renders.  A pass (epoch) is counted in the items of the source read: the
pipeline hands its pass to `ScheduledSource`, which hands each sub-source the pass over that sub-source.

Every source follows `open_dataset`'s item contract; its `lidar` field (the reader's, or every frame's with a
folder source's `lidar=True`) chooses the LiDAR loss for that row; BPNet pseudo ground truth
(`supervision="pseudo"`) comes as a dense, masked `disparity` with `lidar=False`.
"""

from __future__ import annotations

import fractions
import functools

import numpy as np

from acquisition.synthetic import camera_differences, procedural_scene, render_stereo
from rgbnir_jax.contract import CLEAN_KEYS, CONDITIONS, IMAGE_KEYS
from rgbnir_jax.data import detect_format, open_dataset
from rgbnir_jax.data.natural_textures import natural_textures
from rgbnir_jax.data.pipeline import VerticalCropResize, make_pipeline
from rgbnir_jax.data.renders import RenderPolicy, read, render_key
from rgbnir_jax.data.sceneflow import PAPER_SUBSETS

__all__ = ["ProceduralSource", "LidarSupervised", "Head", "ScheduledSource", "build_source", "to_device_batch",
           "make_training_pipeline", "render_policy", "BATCH_KEYS", "CLEAN_TARGET_TASKS", "MIX_MODES"]

# `real` (a captured frame) lets the photometric auxiliary pick the real frames (tasks.real_frames); the clean
# RGB travels only for the tasks that read it
BATCH_KEYS = (*IMAGE_KEYS, *CLEAN_KEYS, "disparity", "valid", "fx", "baseline_m", "lidar", "real")
# the tasks whose loss reads the clean RGB: HSVNet's photometric target is the un-augmented RGB (paper Sec. 4.1)
CLEAN_TARGET_TASKS = ("image_fusion",)
MIX_MODES = ("weights", "concat")


class ProceduralSource:
    """`num_scenes` procedural stereo scenes (exact dense disparity), rendered to RGB-NIR (`render=False`: NIR
    is the albedo's luminance, much faster).  Pass e renders scene i as render r = `render.render_index(e)`
    (`RenderPolicy`: a fresh one per epoch, or one of a fixed set) with the key `render_key(seed, i, r)` under
    the lighting condition `CONDITIONS[(i + r) % 4]`, so every scene goes through the four conditions in turn.
    The scene geometry is made on first use and cached (the render is what changes between passes); the same
    seed gives the same items.  `source[i]` is pass 0's item.  `style="world"`: world-like scenes textured with
    `natural_textures()`, whose two views then differ as a real pair's cameras do (`camera_differences`, drawn
    from (seed, i, r))."""

    def __init__(self, num_scenes: int, height: int, width: int, *, seed: int = 0, render: bool = True,
                 render_policy: RenderPolicy | None = None, geometry: str = "toy", style: str = "planar"):
        if num_scenes < 1:
            raise ValueError(f"num_scenes must be positive, got {num_scenes}")
        self.num_scenes, self.height, self.width, self.seed, self.render = num_scenes, height, width, seed, render
        self.render_policy = render_policy or RenderPolicy()
        self.geometry, self.style = geometry, style

    def __len__(self) -> int:
        return self.num_scenes

    @functools.lru_cache(maxsize=4096)
    def scene(self, i: int) -> dict:
        """Scene i's geometry and albedo (`procedural_scene`), cached."""
        world = dict(style="world", textures=natural_textures()) if self.style == "world" else {}
        return procedural_scene(self.seed * 100003 + int(i), self.height, self.width, geometry=self.geometry, **world)

    def __getitem__(self, i: int) -> dict:
        return self.at_epoch(i, 0)

    def at_epoch(self, i: int, epoch: int) -> dict:
        i = int(i)
        if not 0 <= i < self.num_scenes:
            raise IndexError(i)
        scene = self.scene(i)
        r = self.render_policy.render_index(epoch)
        condition = CONDITIONS[(i + r) % len(CONDITIONS)]
        if self.render:
            out = render_stereo(render_key(self.seed, i, r), scene, condition)
        else:
            lum = lambda x: np.round(x @ np.array([0.299, 0.587, 0.114]))[..., None].astype(np.uint8)  # noqa: E731
            out = {"rgb_left": scene["rgb_left"], "rgb_right": scene["rgb_right"],
                   "nir_left": lum(scene["rgb_left"]), "nir_right": lum(scene["rgb_right"])}
        if self.style == "world":
            out, _ = camera_differences(np.random.default_rng([self.seed, i, r]), {k: out[k] for k in IMAGE_KEYS})
        K = scene["K"]
        return {k: out[k] for k in IMAGE_KEYS} | {
            "rgb_left_clean": scene["rgb_left"], "rgb_right_clean": scene["rgb_right"],
            "frame_id": f"{i:06d}", "disparity": scene["disparity_left"], "condition": condition,
            "dense_gt": "exact", "lidar": False, "render_index": r,
            "calibration": {"fx": float(K[0, 0]), "baseline_m": float(scene["baseline"]), "K_left": K}}


class LidarSupervised:
    """A view of a dataset whose items are supervised by their LiDAR points (`item["lidar"] = True`)."""

    def __init__(self, dataset):
        self.dataset = dataset
        self.root = getattr(dataset, "root", None)

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i):
        return self.at_epoch(i, 0)

    def at_epoch(self, i, epoch):
        return {**read(self.dataset, i, epoch), "lidar": True}


class Head:
    """The first `floor(fraction * len(dataset))` items of a dataset, in its order: the release takes the first
    half of Driving's list and the first tenth of FlyingThings3D's (`train_model/ddp_raft_alter.py`,
    `input_list[: len // 2]`, `[: len // 10]`)."""

    def __init__(self, dataset, fraction: float):
        if not 0 < fraction <= 1:
            raise ValueError(f"fraction must be in (0, 1], got {fraction}")
        self.dataset = dataset
        self.root = getattr(dataset, "root", None)
        # exact for decimal fractions: 0.1 * 70 is 7, not 7.000000000000001 floored by luck
        self.length = int(fractions.Fraction(str(fraction)) * len(dataset))
        if self.length < 1:
            raise ValueError(f"fraction {fraction} of {len(dataset)} items keeps none")

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, i):
        return self.at_epoch(i, 0)

    def at_epoch(self, i, epoch):
        if not 0 <= int(i) < self.length:
            raise IndexError(i)
        return read(self.dataset, i, epoch)


@functools.lru_cache(maxsize=8)
def _permutation(seed: int, tag: int, epoch: int, n: int) -> np.ndarray:
    """The order of pass `epoch` over n items (cached: consecutive items of a pass share it)."""
    return np.random.default_rng([seed, tag, epoch]).permutation(n)


class ScheduledSource:
    """`first_epochs` shuffled passes over `first`, then an endless-enough mixture of `mixed` (a list of
    datasets); every index maps to one (source, item, pass) from `seed` alone, so the order and the renders
    are deterministic and resumable.  `length` bounds the items of one pass over this source.

    `mix="weights"`: each item is drawn from source k with probability `weights[k]` (with replacement); the
    pass it belongs to is `first_epochs + m // M` for the m-th mixture item, M = the mixed sources' total size.
    `mix="concat"` (the release: one list of the real frames, half of Driving and a tenth of FlyingThings3D,
    shuffled each epoch, `train_model/ddp_raft_alter.py`): shuffled passes over the concatenation of `mixed`
    (`weights` unused), pass `first_epochs + m // M`.  A pass over `first` or the mixture gives each synthetic
    frame its render of that pass (`renders`); read past `length` (pass p of this source), it continues at
    item `p * length + i` of the schedule.
    """

    def __init__(self, first, mixed, weights, *, first_epochs: int, length: int, seed: int, mix: str = "weights"):
        if mix not in MIX_MODES:
            raise ValueError(f"mix must be one of {MIX_MODES}, got {mix!r}")
        self.first, self.mixed, self.first_epochs, self.mix = first, list(mixed), int(first_epochs), mix
        w = np.asarray(weights, np.float64)
        if len(w) != len(self.mixed) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(f"weights {weights} must be non-negative, one per mixed source")
        self.cum = np.cumsum(w / w.sum())
        self.offsets = np.cumsum([0] + [len(s) for s in self.mixed])  # the concatenation's source boundaries
        self.seed, self.length = int(seed), int(length)
        self.n_first = len(first) * self.first_epochs

    def __len__(self) -> int:
        return max(self.length, self.n_first + 1)

    def __getitem__(self, i: int):
        return self.at_epoch(i, 0)

    def at_epoch(self, i: int, epoch: int):
        i = int(epoch) * len(self) + int(i)  # the position in the whole schedule
        if i < self.n_first:
            epoch, j = divmod(i, len(self.first))
            return read(self.first, int(_permutation(self.seed, 0, epoch, len(self.first))[j]), epoch)
        m = i - self.n_first
        total = int(self.offsets[-1])
        mixture_pass, j = divmod(m, total)
        if self.mix == "concat":
            g = int(_permutation(self.seed, 1 << 21, mixture_pass, total)[j])
            k = int(np.searchsorted(self.offsets, g, side="right")) - 1
            return read(self.mixed[k], g - int(self.offsets[k]), self.first_epochs + mixture_pass)
        rng = np.random.default_rng([self.seed, 1 << 20, i])
        src = self.mixed[int(np.searchsorted(self.cum, rng.random(), side="right").clip(0, len(self.mixed) - 1))]
        return read(src, int(rng.integers(len(src))), self.first_epochs + mixture_pass)


def _folder_options(spec, *, seed: int, policy: RenderPolicy) -> dict:
    """`open_dataset` options of a folder spec: `supervision` and `lidar_to_camera` (released layout only);
    a SceneFlow folder's renders (the run's `seed` and the render policy) and `subsets` (other layouts
    ignore it)."""
    options = {"supervision": spec.get("supervision", "lidar")}
    if spec.get("lidar_to_camera"):
        options["lidar_to_camera"] = spec.lidar_to_camera
    layout = detect_format(spec.root)
    if layout == "released":
        return options
    if options != {"supervision": "lidar"}:
        raise ValueError(f"{spec.root}: supervision / lidar_to_camera apply to the released layout only, "
                         f"got {options}")
    if layout != "sceneflow":
        return {}
    return {"seed": seed, "render": policy, "subsets": tuple(spec.get("subsets", PAPER_SUBSETS))}


def render_policy(data_cfg) -> RenderPolicy:
    """`data.render` ("per_epoch" or "fixed") with `data.renders_per_frame` (fixed only)."""
    return RenderPolicy(data_cfg.get("render", "per_epoch"), int(data_cfg.get("renders_per_frame", 10)))


def _one(spec, *, seed: int = 0, policy: RenderPolicy | None = None, clean_target: bool = False,
         captured_frames: bool = False, name: str = "data.train"):
    """A dataset from a spec: {'kind': 'procedural', num_scenes, height, width, seed, render, geometry, style} or
    {'kind': 'folder', 'root': path, 'supervision': 'lidar' | 'pseudo', 'lidar': bool, 'lidar_to_camera',
    'fraction', 'subsets'}.  Procedural renders take the spec's own seed, a SceneFlow folder's the run's `seed`.
    `clean_target`: the task needs the clean RGB, which folders in the released layout (captured or
    pre-rendered frames) do not hold: a ValueError naming the config key, unless `captured_frames` admits
    the released layout's captured frames (`pipeline.to_training_example`)."""
    policy = policy or RenderPolicy()
    if spec.kind == "procedural":
        return ProceduralSource(spec.num_scenes, spec.height, spec.width, seed=spec.seed, render=spec.render,
                                render_policy=policy, geometry=spec.get("geometry", "toy"),
                                style=spec.get("style", "planar"))
    if spec.kind == "folder":
        layout = detect_format(spec.root)
        if clean_target and layout != "sceneflow" and not (captured_frames and layout == "released"):
            hint = "; or set config.image_fusion.real_frames=True to train on its captured frames" if (
                layout == "released") else ""
            raise ValueError(f"config.{name}: folder {spec.root!r} ({layout} layout) has no 'rgb_left_clean', the "
                             "clean RGB the image-fusion target needs (paper Sec. 4.1); use a SceneFlow folder "
                             "(rendered on the fly) or procedural scenes" + hint)
        ds = open_dataset(spec.root, **_folder_options(spec, seed=seed, policy=policy))
        ds = LidarSupervised(ds) if spec.lidar else ds
        fraction = float(spec.get("fraction", 1.0))
        return ds if fraction == 1.0 else Head(ds, fraction)
    raise ValueError(f"data source kind must be 'procedural' or 'folder', got {spec.kind!r}")


def build_source(data_cfg, *, num_items: int, seed: int, clean_target: bool = False, captured_frames: bool = False):
    """The dataset the pipeline reads and whether the pipeline shuffles it: `data.train` alone, or, when
    `data.mixed` lists sources, the `ScheduledSource` of `data.first_epochs` passes over `data.train` then the
    `data.mixed` mixture (`data.mix`: "weights" or "concat").  `clean_target`, `captured_frames`: see `_one`."""
    policy = render_policy(data_cfg)
    target = dict(clean_target=clean_target, captured_frames=captured_frames)
    first = _one(data_cfg.train, seed=seed, policy=policy, **target)
    mixed = data_cfg.get("mixed") or []
    if not mixed:
        return first, True
    sources = [_one(s, seed=seed, policy=policy, name=f"data.mixed.{i}", **target) for i, s in enumerate(mixed)]
    weights = [s.weight for s in mixed]
    return ScheduledSource(first, sources, weights, first_epochs=data_cfg.first_epochs, length=num_items,
                           seed=seed, mix=data_cfg.get("mix", "weights")), False


def make_training_pipeline(config):
    """The trainer's grain pipeline of `config` (its data section, seed, batch size, steps and task): endless,
    deterministic in `config.seed`, with the clean RGB for the tasks that need it (`CLEAN_TARGET_TASKS`; the
    image fusion's captured frames, with `image_fusion.real_frames`, hold zeros there)."""
    data = config.data
    clean = config.task in CLEAN_TARGET_TASKS
    captured = clean and bool(config[config.task].get("real_frames", False))
    source, shuffle = build_source(data, num_items=(config.num_steps + 1) * config.batch_size, seed=config.seed,
                                   clean_target=clean, captured_frames=captured)
    return make_pipeline(source, batch_size=config.batch_size, crop=tuple(data.crop), seed=config.seed,
                         shuffle=shuffle and data.shuffle, num_epochs=None, clean_target=clean,
                         captured_frames=captured,
                         crop_mode=data.get("crop_mode", "random"), **pipeline_options(data),
                         worker_count=data.workers, read_threads=data.read_threads,
                         prefetch_batches=data.prefetch_batches)


def vertical_crop_subsets(data_cfg) -> tuple[str, ...] | None:
    """The SceneFlow subsets `data.vertical_crop_resize` stretches: its tuple of subset names (() for none);
    a boolean, as configs written before the per-subset form hold, is every frame (True, None) or none."""
    value = data_cfg.vertical_crop_resize
    if isinstance(value, bool):
        return None if value else ()
    return tuple(value)


def pipeline_options(data_cfg) -> dict:
    """The augmentation keywords of `make_pipeline` that `data_cfg` asks for (what the trainer passes)."""
    subsets = vertical_crop_subsets(data_cfg)
    return {"augment": bool(data_cfg.augment), "disparity_shift": bool(data_cfg.disparity_shift),
            "vertical_crop_resize": VerticalCropResize(subsets=subsets) if subsets != () else False,
            "color_augment": bool(data_cfg.get("color_augment", False))}


def to_device_batch(batch: dict) -> dict[str, np.ndarray]:
    """The arrays the step reads (see `rgbnir_jax.training.tasks`): `BATCH_KEYS`, the clean RGB only where the
    pipeline kept it (`clean_target`)."""
    return {k: np.asarray(batch[k]) for k in BATCH_KEYS if k in batch}
