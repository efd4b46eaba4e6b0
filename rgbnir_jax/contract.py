"""The data contract: the names every layer agrees on (a reader's item, a training batch, a capture's frame,
an image handed to a model), and the checks at every public boundary: `as_image_batch`,
`as_initial_disparity` and friends raise `ValueError` naming the argument and what was wrong, before anything
is traced (inside `jit` only shapes and dtypes can be checked).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

CONDITIONS = ("day", "night", "indoor", "dark-indoor")
UNKNOWN_CONDITION = "unknown"

# the four images of a frame, also the rig's stream names: each JAI FS-1600D has an RGB and a NIR sensor behind
# one lens; IMAGE_FILES: where a frame folder of the released layout keeps them (data/README.md)
IMAGE_KEYS = ("rgb_left", "rgb_right", "nir_left", "nir_right")
STREAM_NAMES = IMAGE_KEYS
IMAGE_FILES = {"rgb_left": "rgb/left.png", "rgb_right": "rgb/right.png",
               "nir_left": "nir/left.png", "nir_right": "nir/right.png"}
# The clean RGB a synthetic frame was rendered from (SceneFlow's image, a procedural scene's albedo): the
# image-fusion target (Kim and Baek 2025, Sec. 4.1: the photometric loss is to the original RGB).
CLEAN_KEYS = ("rgb_left_clean", "rgb_right_clean")
DISTORTED_SUFFIX = "_distorted"  # raw captures: `rgb/left_distorted.png`, ... (release `dataloader/inputs.py`)

PAD_DIVISOR = 32  # the stride models pad their inputs to (the reference demo's `InputPadder(divis_by=32)`)

# The released rig's stereo geometry, for synthetic scenes that should look like its frames.  Baseline: 133 mm
# (the paper, Sec. 3; reference notes Sec. 3).  Focal length: the released calibration's `mtx_left[0, 0]` is not in
# the notes nor in the release's code, so this is an assumption, stated as a fraction of the image width: 1.2 W
# (a 45 degree horizontal field of view, 864 px at the release's 720 columns, e.g. a 6 mm lens on the FS-1600D's
# 2 x 2-binned 6.9 um pixels).  Depths: the paper's scenes are campus streets and buildings, indoors and out; the
# procedural "rig" scenes put their background 6 to 30 m away and their objects 1.2 to 12 m (our choice).
RIG_BASELINE_M = 0.133
RIG_FOCAL_PER_WIDTH = 1.2
RIG_BACKGROUND_DEPTH_M = (6.0, 30.0)
RIG_OBJECT_DEPTH_M = (1.2, 12.0)
SCENE_GEOMETRIES = ("toy", "rig")  # procedural scenes: disparities scaled to the width (fx = W, B = 0.1), or the rig's

COMPUTE_DTYPES = ("float32", "bfloat16", "auto")  # auto: bfloat16 where it is faster (rgbnir_jax.ops.machine)


def condition_or_unknown(value: Any) -> str:
    """`value` if it names one of `CONDITIONS`, else "unknown"."""
    value = value.decode() if isinstance(value, bytes) else str(value)
    return value if value in CONDITIONS else UNKNOWN_CONDITION


def camera_of(stream: str) -> str:
    """The camera ("left" or "right") a stream belongs to; both sensors of a camera share its clock."""
    if stream not in STREAM_NAMES:
        raise ValueError(f"stream must be one of {STREAM_NAMES}, got {stream!r}")
    return stream.split("_", 1)[1]


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _as_numeric_array(value: Any, name: str, holds: str):
    """`value` as an array (a jax or numpy one as it is) of integers or floats; ValueError naming `name` and
    saying it must hold `holds` otherwise."""
    if not hasattr(value, "shape") or not hasattr(value, "dtype"):
        try:
            value = np.asarray(value)
        except Exception as err:  # noqa: BLE001 -- anything that is not an array
            raise ValueError(f"{name} must be an array, got {type(value).__name__}") from err
    dtype = np.dtype(value.dtype)
    if dtype == np.bool_ or not (np.issubdtype(dtype, np.floating) or np.issubdtype(dtype, np.integer)):
        raise ValueError(f"{name} must hold {holds}, got dtype {dtype}")
    return value


def as_image_batch(value: Any, name: str, *, channels: int | tuple[int, ...] = 3, allow_2d: bool = False):
    """Validate an image (H, W, C) or batch (N, H, W, C) in 0..255 and return it batched (N, H, W, C).

    Args:
      value: uint8 or float array (numpy or jax; a tracer inside `jit` is checked for shape and dtype only).
      name: the argument's name, for error messages.
      channels: the accepted channel counts.
      allow_2d: also accept single-channel (N, H, W) / (H, W) images (a channel axis is added).
    Raises:
      ValueError: naming `name` and what was wrong (type, rank, channels, empty, non-finite, range).
    """
    accepted = (channels,) if isinstance(channels, int) else tuple(channels)
    value = _as_numeric_array(value, name, "uint8 or float values in 0..255")
    dtype = np.dtype(value.dtype)
    if allow_2d and value.ndim in (2, 3) and (value.ndim == 2 or value.shape[-1] not in accepted):
        value = value[..., None]
    if value.ndim == 3:
        value = value[None]
    if value.ndim != 4:
        expected = "(H, W, C) or (N, H, W, C)" + (", (H, W) or (N, H, W)" if allow_2d else "")
        raise ValueError(f"{name} must have shape {expected}, got shape {tuple(value.shape)}")
    if value.shape[-1] not in accepted:
        raise ValueError(f"{name} must have {' or '.join(map(str, accepted))} channels in the last axis (NHWC), "
                         f"got shape {tuple(value.shape)}")
    if 0 in value.shape:
        raise ValueError(f"{name} is empty: shape {tuple(value.shape)}")
    if dtype != np.uint8 and _is_concrete(value):
        host = np.asarray(value)
        if not np.all(np.isfinite(host)):
            raise ValueError(f"{name} contains non-finite values (NaN or inf)")
        low, high = float(host.min()), float(host.max())
        if low < 0 or high > 255:
            raise ValueError(f"{name} must lie in 0..255, got values in [{low:g}, {high:g}]")
    return value


def check_not_unit_range(batch, name: str) -> None:
    """Refuse a float image whose values all lie in 0..1 (and are not all 0): most likely a 0..1 image that
    the models would read as almost black, since they take 0..255.  uint8 images and tracers are not checked."""
    if np.dtype(batch.dtype) == np.uint8 or not _is_concrete(batch):
        return
    high = float(np.max(np.asarray(batch)))
    if 0 < high <= 1:
        raise ValueError(f"{name} holds float values in [0, {high:g}]: images are read as 0..255, so this "
                         f"looks like a 0..1 image; pass {name} * 255 (or uint8)")


def as_initial_disparity(value: Any, shape: tuple) -> jax.Array:
    """Validate a warm start: (N, H, W) (or (H, W) when N = 1) finite, non-negative disparity in pixels;
    float32 (N, H, W).

    `shape` is the images' (N, H, W).  Raises ValueError naming `init`.
    """
    value = _as_numeric_array(value, "init", "disparities in pixels (a float array)")
    if value.ndim == 2 and shape[0] == 1:
        value = value[None]
    if tuple(value.shape) != tuple(shape):
        raise ValueError(f"init must be the images' (N, H, W) = {tuple(shape)} disparity, got shape "
                         f"{tuple(value.shape)}")
    if _is_concrete(value):
        host = np.asarray(value)
        if not np.all(np.isfinite(host)):
            raise ValueError("init contains non-finite values (NaN or inf)")
        if host.min() < 0:
            raise ValueError(f"init must be a non-negative disparity in pixels, got values down to "
                             f"{float(host.min()):g}; clip a previous result with np.maximum(init, 0)")
    return jnp.asarray(value, jnp.float32)


def as_uint8_image(value: Any, name: str, *, channels: int | None = None) -> np.ndarray:
    """One (H, W, C) (or (H, W)) image, uint8 or float in 0..255, as a uint8 (H, W, C) numpy array."""
    batch = as_image_batch(np.asarray(value), name, channels=channels or (1, 3, 4), allow_2d=True)
    if batch.shape[0] != 1 or np.ndim(value) == 4:
        raise ValueError(f"{name} must be one image (H, W, C), got shape {np.shape(value)}")
    image = batch[0]
    return image if image.dtype == np.uint8 else np.round(image).astype(np.uint8)


def check_same_shape(a, b, name_a: str, name_b: str, *, channels_may_differ: bool = False) -> None:
    """Both batches describe the same images: equal N, H, W (and C unless `channels_may_differ`)."""
    sa, sb = tuple(a.shape), tuple(b.shape)
    if (sa[:3] != sb[:3]) if channels_may_differ else (sa != sb):
        raise ValueError(f"{name_a} and {name_b} must have the same shape, got {sa} and {sb}")


def check_positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def check_iters(iters: Any) -> int:
    return check_positive_int(iters, "iters")


def check_unit_interval(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
    return float(value)


def check_choice(value: Any, name: str, choices: tuple) -> Any:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


def parse_compute_dtype(compute_dtype: Any) -> str:
    """'float32' | 'bfloat16' | 'auto' (or the numpy/jnp dtypes) -> the name; ValueError otherwise."""
    try:
        key = compute_dtype if isinstance(compute_dtype, str) else np.dtype(compute_dtype).name
    except TypeError:
        key = None
    return check_choice(key, "compute_dtype", COMPUTE_DTYPES) if key in COMPUTE_DTYPES else \
        check_choice(compute_dtype, "compute_dtype", COMPUTE_DTYPES)
