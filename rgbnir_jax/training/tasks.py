"""What each config trains: its variables and its loss, as `Task(init_variables, loss_fn)`.

`loss_fn(params, model_state, batch, key) -> (loss, metrics)` is pure.  `batch` holds device arrays:
`rgb_left`, `rgb_right` (B, H, W, 3) and `nir_left`, `nir_right` (B, H, W, 1) uint8 0..255 (and for the
image fusion the clean `rgb_left_clean`, `rgb_right_clean` they were rendered from), `disparity`
(B, H, W) float32 px (NaN unknown), `valid` (B, H, W) bool, `fx` (B,) px, `baseline_m` (B,) metres, `lidar`
(B,) bool (the sample's ground truth is sparse LiDAR: LiDAR loss instead of the dense sequence loss).
Batch norms run on their running statistics (frozen BN, the recipe), so `model_state` is read, never written.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any, Callable

import jax.numpy as jnp

from rgbnir_jax.contract import CLEAN_KEYS
from rgbnir_jax.fusion.learned import image_fusion_forward
from rgbnir_jax.inference import load_feature_fusion_model, load_image_fusion_model, load_stereo_model
from rgbnir_jax.inference.programs import build_module
from rgbnir_jax.models.refinement import stereo_forward
from rgbnir_jax.inference.registry import model_kind
from rgbnir_jax.ops import compute_dtype as resolve_dtype, kernel_set
from rgbnir_jax.training import losses
from rgbnir_jax.training.config import architecture

__all__ = ["Task", "make_task", "build"]


@dataclasses.dataclass(frozen=True)
class Task:
    init_variables: Callable[[], Any]  # () -> {'params': ..., 'batch_stats': ...}
    loss_fn: Callable  # (params, model_state, batch, key) -> (loss, metrics)


def _supervised(preds, batch, cfg, key, *, left=None, right=None):
    """Dense sequence loss (+ LiDAR loss on `lidar` samples, + photometric warp auxiliary) of (n, B, H, W)."""
    lidar = batch["lidar"][:, None, None]
    valid = batch["valid"]
    dense = losses.sequence_loss(preds, batch["disparity"], valid & ~lidar, gamma=cfg.loss.gamma,
                                 max_disparity=cfg.loss.max_disparity, weighting=cfg.loss.weighting)
    parts = {"sequence_loss": dense}
    loss = dense
    if cfg.loss.lidar_weight > 0:
        lid = losses.lidar_sequence_loss(preds, batch["disparity"], valid & lidar, batch["fx"], batch["baseline_m"],
                                         gamma=cfg.loss.gamma, weighting=cfg.loss.weighting,
                                         radius=cfg.loss.lidar_radius,
                                         max_points=cfg.loss.lidar_max_points, key=key)  # a fresh sample per step
        parts["lidar_loss"] = lid
        loss = loss + cfg.loss.lidar_weight * lid
    if cfg.loss.photometric_weight > 0:
        photo = losses.photometric_warp_loss(preds[-1], left, right)
        parts["photometric_loss"] = photo
        loss = loss + cfg.loss.photometric_weight * photo
    metrics = losses.disparity_metrics(preds[-1], batch["disparity"], valid, max_disparity=cfg.loss.max_disparity)
    return loss, {**parts, **metrics}


def _as_rgb(x):
    return jnp.broadcast_to(x, x.shape[:3] + (3,)).astype(jnp.float32)


def raft_stereo_task(cfg) -> Task:
    """RAFT-Stereo fine-tuning on `cfg.raft_stereo.modality` ('rgb' or 'nir', NIR repeated to 3 channels)."""
    arch = architecture(cfg)
    model = build("raft_stereo", arch, cfg)
    modality = cfg.raft_stereo.modality

    def init():
        return load_stereo_model(cfg.init_checkpoint or None, arch, seed=cfg.seed).variables

    def loss_fn(params, model_state, batch, key):
        left, right = _as_rgb(batch[f"{modality}_left"]), _as_rgb(batch[f"{modality}_right"])
        _, flow = stereo_forward(model, {"params": params, **model_state}, (left, right), cfg.train_iters,
                                 all_predictions=True)
        return _supervised(-flow.astype(jnp.float32), batch, cfg, key, left=left, right=right)

    return Task(init, loss_fn)


def feature_fusion_task(cfg) -> Task:
    """The paper's feature-fusion stereo network on RGB and NIR stereo pairs."""
    arch = architecture(cfg)
    model = build("feature_fusion", arch, cfg, fusion_stats=cfg.feature_fusion.fusion_stats,
                  per_image_encoder=cfg.memory.per_image_encoder, remat_fusion=cfg.memory.remat_fusion)

    def init():
        return load_feature_fusion_model(cfg.init_checkpoint or None, arch, seed=cfg.seed).variables

    def loss_fn(params, model_state, batch, key):
        images = tuple(batch[k].astype(jnp.float32) for k in ("rgb_left", "rgb_right", "nir_left", "nir_right"))
        _, flow = stereo_forward(model, {"params": params, **model_state}, images, cfg.train_iters,
                                 all_predictions=True)
        return _supervised(-flow.astype(jnp.float32), batch, cfg, key, left=images[0], right=images[1])

    return Task(init, loss_fn)
def image_fusion_task(cfg) -> Task:
    """HSVNet: photometric loss (0.85 L1 + 0.15 DSSIM) of the fused rendered pair to the clean RGB it was
    rendered from, plus the disparity loss of a frozen RAFT-Stereo run on the fused pair.  Parameters live
    under `fusion/...` and `stereo/...`."""
    section = cfg.image_fusion
    fusion = build("image_fusion", None, cfg, fusion_stats=section.fusion_stats)
    arch = architecture(cfg)
    stereo = build("raft_stereo", arch, cfg)

    def init():
        f = load_image_fusion_model(cfg.init_checkpoint or None, seed=cfg.seed).variables
        s = load_stereo_model(section.stereo_checkpoint or None, arch, seed=cfg.seed + 1).variables
        return {c: {"fusion": f.get(c, {}), "stereo": s.get(c, {})} for c in set(f) | set(s)}

    def loss_fn(params, model_state, batch, key):
        fv = {"params": params["fusion"], **{c: v["fusion"] for c, v in model_state.items()}}
        sv = {"params": params["stereo"], **{c: v["stereo"] for c, v in model_state.items()}}
        both = lambda keys: jnp.concatenate([batch[k] for k in keys], 0).astype(jnp.float32)
        b = batch["rgb_left"].shape[0]
        # the rendered (relit, noisy) pair in, the clean RGB it was rendered from as the target (Sec. 4.1);
        # the stereo pair is fused in one batch, as the release does
        fused = image_fusion_forward(fusion, fv, both(("rgb_left", "rgb_right")), both(("nir_left", "nir_right")))
        photo = losses.image_fusion_loss(fused, both(CLEAN_KEYS))
        _, flow = stereo_forward(stereo, sv, (fused[:b], fused[b:]), cfg.train_iters, all_predictions=True)
        disp_loss, metrics = _supervised(-flow.astype(jnp.float32), batch, cfg, key)
        loss = section.image_weight * photo + section.disparity_weight * disp_loss
        return loss, {**metrics, "image_loss": photo, "disparity_loss": disp_loss}

    return Task(init, loss_fn)


def build(kind: str, arch: Any, cfg, **options):
    """The flax module of `kind` in the config's precision and kernel set (and, for the networks with a
    frozen full-resolution encoder, `cfg.memory.stem_dtype`)."""
    dtype = resolve_dtype(cfg.compute_dtype)
    if kind != "raft_stereo":
        options["stem_dtype"] = jnp.float32 if cfg.memory.stem_dtype == "float32" else jnp.dtype(dtype)
    return build_module(kind, arch, compute_dtype=dtype, kernels=cfg.kernels, **options)


def make_task(cfg) -> Task:
    """The task of a validated config (`rgbnir_jax.training.config.validate`), from the model registry;
    says on stderr which precision and kernels the machine got."""
    dtype, kernels = resolve_dtype(cfg.compute_dtype), kernel_set(cfg.kernels)
    print(f"{cfg.task}: compute_dtype {dtype}" + (" (auto)" if cfg.compute_dtype == "auto" else "")
          + f", kernels {kernels.name} ({kernels.formulation})", file=sys.stderr)
    return model_kind(cfg.task).task()(cfg)
