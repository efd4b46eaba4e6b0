"""grain pipelines: a source per reader, read with the pass over the data it belongs to (so synthetic sources
draw a fresh render per epoch, `renders.RenderPolicy`), crops and augmentation consistent across RGB, NIR and
disparity (`augment.py`: the release's disparity shift and vertical crop-resize for synthetic data), static-shape
batches, deterministic for a seed, checkpointable iterators and optional worker processes.

`make_pipeline(dataset, ...)` returns a `grain.IterDataset`; `iter(ds)` gives an iterator with
`get_state()` / `set_state(state)` for checkpointing.  Each batch is a dict of stacked numpy arrays:
`rgb_left`, `rgb_right` (B, h, w, 3) uint8, `nir_left`, `nir_right` (B, h, w, 1) uint8, with
`clean_target=True` the clean RGB `rgb_left_clean`, `rgb_right_clean` (B, h, w, 3) uint8 a synthetic frame was
rendered from (required: an item without it is an error), `disparity` (B, h, w) float32 (NaN unknown),
`valid` (B, h, w) bool, `fx` (B,) px, `baseline_m` (B,) metres, the supervision `lidar` (B,) bool (sparse LiDAR ground
truth), `real` (B,) bool (a captured frame: the item's `source` is "real") and `dense_gt` (B,) str ("exact",
"pseudo" or "none"), and `condition`, `frame_id`, `subset` (B,) str (`subset`: a SceneFlow frame's subset,
else "").

In a multi-process run every process reads only its own rows of each global batch: the global batch of step
s is the examples s*B .. s*B + B - 1 of one shuffled, augmented stream, and process p of P takes the block
p*B/P .. (p+1)*B/P - 1 of it, reading nothing else.
"""

from __future__ import annotations

import pathlib

import grain
import jax
import numpy as np

from rgbnir_jax.contract import CLEAN_KEYS, IMAGE_KEYS, UNKNOWN_CONDITION

from .augment import (CROP_MODES, CentreCropPad, DisparityShift, Photometric, RandomCrop, VerticalCropResize,
                      VerticalFlip, crop_resize, shift_disparity)
from .color_augment import StereoColorJitter
from .renders import read

__all__ = ["make_pipeline", "RandomCrop", "CentreCropPad", "CROP_MODES", "Photometric", "VerticalFlip",
           "DisparityShift", "VerticalCropResize", "shift_disparity", "crop_resize", "to_training_example"]

STRING_FIELDS = ("condition", "frame_id", "dense_gt", "subset")


def to_training_example(item: dict, *, clean_target: bool = False, captured_frames: bool = False,
                        source: str = "dataset") -> dict:
    """Keep the fields a batch needs (fixed dtypes), dropping per-frame extras of varying size.

    `clean_target`: keep `rgb_left_clean`, `rgb_right_clean` (the un-augmented RGB a synthetic frame was
    rendered from: the image-fusion target, paper Sec. 4.1); an item without them is a ValueError naming
    `source`, the frame and the key, never a silent fall-back to the rendered RGB.  `captured_frames`: a
    captured frame (the item's `source` is "real"), which has no clean RGB, is kept with zeros in its place;
    its `real` flag tells the loss that it has no target (`losses.image_fusion_loss(samples=...)`).  Without
    `clean_target` they are dropped (no other task reads them, and sources with and without them then batch
    together).
    """
    disp = np.asarray(item["disparity"], np.float32)
    clean = {}
    captured = item.get("source") == "real"
    for k in CLEAN_KEYS if clean_target else ():
        if k in item:
            clean[k] = np.asarray(item[k], np.uint8)
        elif captured and captured_frames:
            clean[k] = np.zeros(np.shape(item[k.removesuffix("_clean")]), np.uint8)
        else:
            hint = ("; train it on frames rendered on the fly (SceneFlow folders, procedural scenes)" if not captured
                    else "; config.image_fusion.real_frames=True trains on captured frames (no photometric term)")
            raise ValueError(f"{source}: frame {str(item.get('frame_id', '?'))!r} has no {k!r}, the clean RGB "
                             "the image-fusion target needs (paper Sec. 4.1)" + hint)
    return {**{k: np.asarray(item[k], np.uint8) for k in IMAGE_KEYS}, **clean, "disparity": disp,
            "valid": np.isfinite(disp), "condition": str(item.get("condition", UNKNOWN_CONDITION)),
            "frame_id": str(item.get("frame_id", "")), "dense_gt": str(item.get("dense_gt", "exact")),
            "subset": str(item.get("subset", "")), "lidar": bool(item.get("lidar", False)), "real": captured,
            "fx": np.float32(item["calibration"]["fx"]),
            "baseline_m": np.float32(item["calibration"]["baseline_m"])}



def _collate(examples):
    out = {}
    for key in examples[0]:
        values = [e[key] for e in examples]
        out[key] = np.asarray(values, dtype=object) if key in STRING_FIELDS else np.asarray(values)
    return out


class _Read:
    """grain's `map_with_index` step: element `position` of the repeated stream is item `index` of `source`
    read in pass `position // len(source)` (`renders.read`), made a training example."""

    def __init__(self, source, clean_target: bool, captured_frames: bool = False):
        self.source, self.length, self.clean_target = source, len(source), bool(clean_target)
        self.captured_frames = bool(captured_frames)
        self.name = _source_name(source)

    def __call__(self, position: int, index: int) -> dict:
        item = read(self.source, index, int(position) // self.length)
        return to_training_example(item, clean_target=self.clean_target, captured_frames=self.captured_frames,
                                   source=self.name)


def _source_name(source) -> str:
    root = getattr(source, "root", None)
    name = getattr(source, "name", None)
    return str(name or (pathlib.Path(root) if root is not None else type(source).__name__))


def make_pipeline(dataset, *, batch_size: int, crop: tuple[int, int], seed: int = 0, shuffle: bool = True,
                  num_epochs: int | None = 1, augment: bool = True, crop_mode: str = "random",
                  clean_target: bool = False, captured_frames: bool = False,
                  disparity_shift: DisparityShift | bool | None = None,
                  vertical_crop_resize: VerticalCropResize | bool | None = None,
                  color_augment: StereoColorJitter | bool | None = None,
                  worker_count: int = 0, read_threads: int = 2, prefetch_batches: int = 2,
                  process_index: int | None = None, process_count: int | None = None) -> grain.IterDataset:
    """A grain pipeline over any reader (`len` + `[i]` items of `open_dataset`'s contract).

    Order: indices -> shuffle (seed, a new order each epoch) -> repeat -> read item i in its pass e
    (`source.at_epoch(i, e)` where the source has it: a fresh render per epoch, see `renders`) ->
    to_training_example -> [disparity_shift] -> [vertical_crop_resize] -> crop -> [augment] -> [color_augment]
    (`StereoColorJitter`: RAFT-Stereo's colour jitter of the RGB pair, True for its defaults) -> this process's
    rows -> batch (drop_remainder, so every batch has the static shape (batch_size / process_count, *crop)) ->
    [workers].  Every random step takes its own generator from `seed` and the element index, so the same seed
    gives the same batches whatever the worker and process counts, and a restored iterator state resumes them.
    `batch_size` is the global batch; `process_index` and `process_count` default to jax's.
    `crop_mode`: "random" (a random `crop` window) or "centre" (`CentreCropPad`: the release's centre crop and
    bottom-right padding, with crop (544, 736)).  `clean_target`: the batches carry the clean RGB and an item
    without it is an error (`to_training_example`), except a captured one with `captured_frames`.
    `disparity_shift` and `vertical_crop_resize` (the release's two geometric augmentations of synthetic
    data; True for the defaults, `VerticalCropResize(subsets=...)` for some SceneFlow subsets only) act on the
    whole frame before the crop, as in the release's dataloader; the shift moves the clean RGB with the inputs.
    `read_threads` threads prepare up to `prefetch_batches` batches ahead (in each of the `worker_count`
    processes, if any).  grain's own defaults, 16 threads and 500 elements, would have the loader render
    hundreds of SceneFlow frames ahead, competing with the train step for a small machine's cores.
    """
    if read_threads < 1 or prefetch_batches < 1:
        raise ValueError(f"read_threads and prefetch_batches must be at least 1, got {read_threads} and "
                         f"{prefetch_batches}")
    if batch_size <= 0:
        raise ValueError(f"batch_size must be positive, got {batch_size}")
    if crop_mode not in CROP_MODES:
        raise ValueError(f"crop_mode must be one of {CROP_MODES}, got {crop_mode!r}")
    if len(dataset) < 1:
        raise ValueError(f"dataset {_source_name(dataset)} is empty")
    index = jax.process_index() if process_index is None else int(process_index)
    count = jax.process_count() if process_count is None else int(process_count)
    if batch_size % count or not 0 <= index < count:
        raise ValueError(f"batch_size {batch_size} must split evenly over {count} processes (this is {index})")
    rows = batch_size // count
    ds = grain.MapDataset.range(len(dataset))
    if shuffle:
        ds = ds.shuffle(seed=seed)
    if num_epochs != 1:
        ds = ds.repeat(num_epochs)
    ds = ds.map_with_index(_Read(dataset, clean_target, captured_frames))
    if disparity_shift:
        ds = ds.random_map(DisparityShift() if disparity_shift is True else disparity_shift, seed=seed + 5)
    if vertical_crop_resize:
        ds = ds.random_map(VerticalCropResize() if vertical_crop_resize is True else vertical_crop_resize,
                           seed=seed + 6)
    if crop_mode == "centre":
        ds = ds.map(CentreCropPad(*crop))
    else:
        ds = ds.random_map(RandomCrop(*crop), seed=seed + 2)
    if augment:
        ds = ds.random_map(VerticalFlip(), seed=seed + 3).random_map(Photometric(), seed=seed + 4)
    if color_augment:
        ds = ds.random_map(StereoColorJitter() if color_augment is True else color_augment, seed=seed + 7)
    # blocks of `rows` consecutive examples; global batch s is blocks s*count .. s*count + count - 1
    ds = ds.batch(rows, drop_remainder=True, batch_fn=_collate)[index::count]
    it = ds.to_iter_dataset(grain.ReadOptions(num_threads=read_threads, prefetch_buffer_size=prefetch_batches))
    if worker_count > 0:
        it = it.mp_prefetch(grain.MultiprocessingOptions(num_workers=worker_count))
    return it
