"""The method registry: which stereo matcher runs on which input image.

A method is a matcher on an input: RAFT-Stereo (`raft-*`) or OpenCV's StereoSGBM (`sgbm-*`, training free) on
RGB, on NIR repeated to three channels, or on a fused image (the simple channel sum, HSV, YCbCr, Awad et al.'s
adaptive fusion, Bayesian, the learned HSVNet image fusion), plus the paper's feature-fusion stereo model
(`feature-fusion`, RGB and NIR in).  The paper's table compares RAFT-Stereo on RGB, on NIR, on HSV fusion, on
learned image fusion, and feature fusion (reference notes, section 6); its other baselines (DarkVision, the
VGG-based fusion, CS-Stereo, CSPD, DPSNet) are registered from `baselines.py` and always skipped, with where
their weights come from.  Each method carries its `source`: the paper or code it follows and the variant used.

`MethodRunner(...)` holds the loaded models and computes, per frame, each input once (a per-frame cache shared
by the matchers) and each method's (H, W) float32 disparity in pixels.  The learned image fusion runs as the
release runs it: the left and right views in one batch, whose statistics its batch norms use (the release's
`HSVNet.forward` concatenates list inputs, and `visualize/image_fusion_viewer.ipynb` passes `[left, right]`);
`learned_fusion="view"` fuses one view per call instead (`eval.py --learned-fusion view`).
"""

from __future__ import annotations

import dataclasses
import fnmatch
import functools
from typing import Any

import cv2
import jax
import numpy as np

from rgbnir_jax.checkpoint import tensor_digest, variables_to_state_dict
from rgbnir_jax.fusion import classical

from .baselines import EXTERNAL_BASELINES

INPUTS = ("rgb", "nir", "channel-sum", "hsv", "ycbcr", "adaptive", "bayesian", "learned")
FUSED_INPUTS = ("channel-sum", "hsv", "ycbcr", "adaptive", "bayesian", "learned")
CLASSICAL_INPUTS = {"channel-sum": "channel_sum", "hsv": "hsv", "ycbcr": "ycbcr", "adaptive": "adaptive",
                    "bayesian": "bayesian"}  # input name -> `classical.CLASSICAL_FUSIONS` key
INPUT_LABELS = {"rgb": "RGB", "nir": "NIR", "channel-sum": "channel sum", "hsv": "HSV fusion",
                "ycbcr": "YCbCr fusion", "adaptive": "Awad et al. adaptive fusion", "bayesian": "Bayesian fusion",
                "learned": "learned image fusion"}
INPUT_SOURCES = {
    "rgb": "RGB as captured",
    "nir": "NIR repeated to 3 channels",
    "channel-sum": "min(RGB + NIR, 255) per channel (the paper's figure)",
    "hsv": "Fredembach & Suesstrunk 2008, V blend 0.5/0.5 (the paper's setting)",
    "ycbcr": "Herrera-Arellano et al. 2019, as the paper's supplement writes it (no public code)",
    "adaptive": "Awad et al. 2019, ColorPreserveFusion.m (RGB variant)",
    "bayesian": "Zhao et al. 2020, BayesFusion.m (per R, G, B channel)",
    "learned": "Kim & Baek 2025, release net/image_fusion.py (HSVNet, stereo pair in one batch)",
}
LEARNED_PER_VIEW = "Kim & Baek 2025, release net/image_fusion.py (HSVNet, one view per batch)"
MATCHER_LABELS = {"raft": "RAFT-Stereo", "sgbm": "SGBM"}
MATCHER_SOURCES = {
    "raft": "RAFT-Stereo, Lipson et al. 2021 (princeton-vl/RAFT-Stereo, its network and checkpoint format)",
    "sgbm": "OpenCV StereoSGBM 3-way (Hirschmuller 2008), rejected pixels filled",
    "feature-fusion": "Kim & Baek 2025, release net/feature_fusion.py (fused and NIR volumes)",
}
LEARNED_FUSION_MODES = ("pair", "view")


class WeightsError(ValueError):
    """A model's weights did not load when its first method ran: the evaluation ends (the runner records
    other errors as one method's and goes on)."""


@dataclasses.dataclass(frozen=True)
class Method:
    """One row of the tables: `name` (command-line id), `label` (table text), `matcher`, `input`, `needs`
    (the model weights it needs: a subset of {"raft", "image_fusion", "feature_fusion"}), `source` (the paper
    or code it follows and the variant used) and `unavailable` (why it can never run here; empty if it can)."""

    name: str
    label: str
    matcher: str
    input: str | None
    needs: frozenset
    source: str = ""
    unavailable: str = ""

    @property
    def needs_nir(self) -> bool:
        """Whether it reads the NIR views (every input but RGB, and feature fusion): the RGB benchmarks lack them."""
        return self.matcher == "feature-fusion" or (self.input is not None and self.input != "rgb")


def _make_registry() -> dict[str, Method]:
    methods = {}
    for matcher in ("raft", "sgbm"):
        for inp in INPUTS:
            needs = set()
            if matcher == "raft":
                needs.add("raft")
            if inp == "learned":
                needs.add("image_fusion")
            methods[f"{matcher}-{inp}"] = Method(
                f"{matcher}-{inp}", f"{MATCHER_LABELS[matcher]} / {INPUT_LABELS[inp]}", matcher, inp,
                frozenset(needs), f"{INPUT_SOURCES[inp]}; {MATCHER_SOURCES[matcher]}")
        if matcher == "raft":  # the other baselines, then the paper's own method, after the RAFT-Stereo rows
            for name, (label, source, why) in EXTERNAL_BASELINES.items():
                methods[name] = Method(name, label, "external", None, frozenset(), source, why)
            methods["feature-fusion"] = Method("feature-fusion", "feature fusion (RGB-NIR stereo)",
                                               "feature-fusion", None, frozenset({"feature_fusion"}),
                                               MATCHER_SOURCES["feature-fusion"])
    return methods


METHODS = _make_registry()


def select_methods(spec: str | list[str] | None) -> list[Method]:
    """Methods named by `spec`: comma/space separated names or shell patterns (`sgbm-*`), or "all" / None.

    Raises ValueError naming `methods` for a name matching nothing.  Order is the registry's (paper) order.
    """
    if spec is None:
        return list(METHODS.values())
    items = spec if isinstance(spec, (list, tuple)) else [spec]
    words = [w for item in items for w in str(item).replace(",", " ").split()]
    chosen = set()
    for word in words or ["all"]:
        hits = list(METHODS) if word == "all" else fnmatch.filter(METHODS, word)
        if not hits:
            raise ValueError(f"methods: {word!r} matches no method; known: {', '.join(METHODS)}")
        chosen.update(hits)
    return [m for name, m in METHODS.items() if name in chosen]


def default_max_disparity(width: int) -> int:
    """SGBM's search range when none is given: a quarter of the width, a multiple of 16, in 16..256 px."""
    return int(min(256, max(16, 16 * int(np.ceil(width / 4 / 16)))))


def sgbm_range(frame: dict, width: int) -> int:
    """SGBM's search range for `frame`: the benchmark's own `ndisp` (Middlebury / ETH3D calib.txt) rounded up to
    a multiple of 16 where the calibration gives it, else `default_max_disparity(width)`."""
    ndisp = frame.get("calibration", {}).get("ndisp")
    if ndisp and ndisp > 0:
        return int(16 * np.ceil(ndisp / 16))
    return default_max_disparity(width)


def _fill_invalid(disp: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill invalid pixels row by row with the smaller (farther) of the nearest valid values left and right."""
    h, w = disp.shape
    cols = np.arange(w)
    left_idx = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right_idx = np.flip(np.minimum.accumulate(np.flip(np.where(valid, cols, w), 1), axis=1), 1)
    rows = np.arange(h)[:, None]
    big = np.float32(np.inf)
    left = np.where(left_idx >= 0, disp[rows, np.clip(left_idx, 0, w - 1)], big)
    right = np.where(right_idx < w, disp[rows, np.clip(right_idx, 0, w - 1)], big)
    filled = np.where(valid, disp, np.minimum(left, right))
    fallback = np.median(disp[valid]) if valid.any() else 1.0
    return np.where(np.isfinite(filled), filled, fallback).astype(np.float32)


def sgbm_disparity(left, right, max_disparity: int, block_size: int = 5) -> tuple[np.ndarray, float]:
    """OpenCV StereoSGBM (3-way) on (H, W, 3) 0..255 images: ((H, W) float32 px with holes filled, density).

    The views are padded on the left by `max_disparity` columns so the left border gets estimates too; the
    pixels SGBM rejects (uniqueness, left-right check, speckles) are filled by `_fill_invalid`; `density` is
    the share it did estimate.
    """
    if max_disparity < 16 or max_disparity % 16:
        raise ValueError(f"max_disparity must be a positive multiple of 16, got {max_disparity!r}")
    left = np.clip(np.rint(np.asarray(left, np.float32)), 0, 255).astype(np.uint8)
    right = np.clip(np.rint(np.asarray(right, np.float32)), 0, 255).astype(np.uint8)
    pad = ((0, 0), (max_disparity, 0), (0, 0))
    lp, rp = np.pad(left, pad, mode="edge"), np.pad(right, pad, mode="edge")
    matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=max_disparity, blockSize=block_size,
                                    P1=8 * 3 * block_size ** 2, P2=32 * 3 * block_size ** 2, disp12MaxDiff=1,
                                    uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                                    mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    raw = matcher.compute(lp, rp)[:, max_disparity:].astype(np.float32) / 16.0  # fixed point, 4 bits
    valid = raw > 0
    return _fill_invalid(raw, valid), float(valid.mean())


@functools.lru_cache(maxsize=None)
def _classical(name: str):
    return jax.jit(classical.CLASSICAL_FUSIONS[CLASSICAL_INPUTS[name]])


class MethodRunner:
    """Runs methods on frames with the loaded models.

    Args:
      models: {"raft": StereoModel, "image_fusion": ImageFusionModel, "feature_fusion": FeatureFusionModel};
        absent or None entries make the methods needing them unavailable.  An entry may also be a model that
        loads at its first use (an object with `load()`, `config`, `compute_dtype`, `kernels` and
        `weights_digest`: `checkpoints.PendingModel`); a failure to load raises `WeightsError`.
      raft_iters, feature_fusion_iters: GRU iterations (None: each model's default).
      max_disparity: SGBM's search range in px (None: `default_max_disparity(width)`).
      learned_fusion: "pair" (default, the release's way: left and right fused in one batch of 2, so its batch
        norms see both views) or "view" (each view fused alone, a batch of 1).
    """

    def __init__(self, models: dict[str, Any] | None = None, *, raft_iters: int | None = None,
                 feature_fusion_iters: int | None = None, max_disparity: int | None = None,
                 learned_fusion: str = "pair"):
        if learned_fusion not in LEARNED_FUSION_MODES:
            raise ValueError(f"learned_fusion must be one of {LEARNED_FUSION_MODES}, got {learned_fusion!r}")
        self.models = {k: v for k, v in (models or {}).items() if v is not None}
        self.raft_iters, self.feature_fusion_iters = raft_iters, feature_fusion_iters
        self.max_disparity = max_disparity
        self.learned_fusion = learned_fusion
        self._fusions: dict[str, Any] = {}
        self._identities: dict[str, dict] = {}

    def missing(self, method: Method) -> list[str]:
        """The model weights `method` needs that are not loaded (empty: it can run).  A method that can never
        run here (`method.unavailable`) gives its own name."""
        if method.unavailable:
            return [method.name]
        return sorted(n for n in method.needs if n not in self.models)

    def model_identity(self, name: str) -> dict:
        """What identifies a loaded model's numbers: a digest of its tensors, its compute dtype and config."""
        model = self.models.get(name)
        if model is None:
            return {}
        if name not in self._identities:
            pending = hasattr(model, "load")
            variables = None if pending else getattr(model, "variables", None)
            config = getattr(model, "config", None)
            digest = tensor_digest(variables_to_state_dict(variables)) if variables is not None else None
            self._identities[name] = {
                "weights": model.weights_digest if pending else digest,
                "dtype": getattr(model, "compute_dtype", None) or None,  # resolved when the model was made
                "kernels": getattr(getattr(model, "kernels", None), "name", None),
                "config": repr(config) if config is not None else None}
        return self._identities[name]

    def parameters(self, method: Method) -> dict:
        """Every setting that changes `method`'s numbers: its matcher and input, iterations (resolved to the
        model's default), SGBM's range, the learned fusion's batching, and each model's identity."""
        out: dict = {"matcher": method.matcher, "input": method.input}
        if method.matcher == "raft":
            model = self.models.get("raft")
            out["iters"] = self.raft_iters or getattr(getattr(model, "config", None), "valid_iters", None)
        elif method.matcher == "feature-fusion":
            model = self.models.get("feature_fusion")
            out["iters"] = self.feature_fusion_iters or getattr(getattr(model, "config", None), "valid_iters", None)
        elif method.matcher == "sgbm":
            out["max_disparity"] = self.max_disparity  # None: from each frame's width or benchmark
        if method.input == "learned":
            out["learned_fusion"] = self.learned_fusion
        for name in sorted(method.needs):
            out[name] = self.model_identity(name)
        return out

    def model(self, name: str) -> Any:
        """The loaded model `name`, loading it now if it loads at its first use (`WeightsError` if it fails)."""
        model = self.models[name]
        if hasattr(model, "load"):
            try:
                self.models[name] = model = model.load()
            except ValueError as err:
                raise WeightsError(str(err)) from err
        return model

    def source(self, method: Method) -> str:
        """`method.source` with this runner's variant (the learned fusion's batching)."""
        if method.input == "learned" and self.learned_fusion == "view":
            return method.source.replace(INPUT_SOURCES["learned"], LEARNED_PER_VIEW)
        return method.source

    def input_pair(self, frame: dict, name: str, cache: dict) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) (H, W, 3) of input `name` for `frame`, computed once per `cache`: RGB and NIR as the
        frame holds them (uint8), fused images float32 in 0..255."""
        if name in cache:
            return cache[name]
        rgb_views = np.stack([frame["rgb_left"], frame["rgb_right"]])
        rgb = rgb_views.astype(np.float32)
        if name != "rgb":
            if "nir_left" not in frame or "nir_right" not in frame:
                raise ValueError(f"input {name!r} needs the NIR views, and frame {frame.get('frame_id')} has none")
            nir_views = np.stack([frame["nir_left"], frame["nir_right"]])
            nir_views = nir_views[..., None] if nir_views.ndim == 3 else nir_views
            nir = nir_views.astype(np.float32)
        # RGB and NIR keep their dtype (uint8): a dark frame in float could pass for a 0..1 image
        if name == "rgb":
            pair = rgb_views
        elif name == "nir":
            pair = np.repeat(nir_views, 3, axis=-1)
        elif name == "learned":
            if "image_fusion" not in self.models:
                raise ValueError("input 'learned' needs the image-fusion model, which is not loaded")
            fuse = self.model("image_fusion").fuse
            if self.learned_fusion == "pair":  # one batch [left, right], as the release fuses a stereo pair
                pair = np.asarray(fuse(rgb_views, nir_views))
            else:
                pair = np.stack([np.asarray(fuse(rgb_views[i:i + 1], nir_views[i:i + 1]))[0] for i in range(2)])
        elif name in CLASSICAL_INPUTS:
            if name not in self._fusions:
                self._fusions[name] = _classical(name)
            pair = np.asarray(self._fusions[name](rgb, nir))
        else:
            raise ValueError(f"input must be one of {INPUTS}, got {name!r}")
        keep = np.uint8 if np.asarray(pair).dtype == np.uint8 else np.float32
        cache[name] = (np.asarray(pair[0], keep), np.asarray(pair[1], keep))
        return cache[name]

    def disparity(self, method: Method, frame: dict, cache: dict) -> tuple[np.ndarray, dict]:
        """((H, W) float32 disparity of the left view in px, extra per-frame info such as SGBM's density)."""
        if method.unavailable:
            raise ValueError(f"method {method.name} cannot run here: {method.unavailable}")
        missing = self.missing(method)
        if missing:
            raise ValueError(f"method {method.name} needs {', '.join(missing)} weights, not loaded")
        if method.matcher == "feature-fusion":
            out = self.model("feature_fusion").disparity(
                *(np.asarray(frame[k]) for k in ("rgb_left", "rgb_right", "nir_left", "nir_right")),
                iters=self.feature_fusion_iters)
            return np.asarray(out)[0].astype(np.float32), {}
        left, right = self.input_pair(frame, method.input, cache)
        if method.matcher == "raft":
            out = self.model("raft").disparity(left, right, iters=self.raft_iters)
            return np.asarray(out)[0].astype(np.float32), {}
        max_disp = self.max_disparity or sgbm_range(frame, left.shape[1])
        disp, density = sgbm_disparity(left, right, max_disp)
        return disp, {"density": density}
