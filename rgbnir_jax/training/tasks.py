"""What each config trains: its variables and its loss, as `Task(init_variables, loss_fn, kernels)`.

`make_task(cfg)` is the trainer's setup of the model: it resolves the config's "auto" settings once (its
`compute_dtype` and `kernels` become the concrete values, in `cfg` itself, so the printed line, the run's
`config.json` and its `run.json` (`machine_record`) hold what ran) and hands each task the resolved `Kernels`.

`loss_fn(params, model_state, batch, key) -> (loss, metrics)` is pure.  `batch` holds the pipeline's arrays
(`rgbnir_jax.data.pipeline`, the keys `training.data.BATCH_KEYS`): a row with `lidar` set takes the LiDAR loss
instead of the dense sequence loss, `real` marks a captured frame.  Batch norms run on their running
statistics (frozen BN, the recipe), so `model_state` is read, never written.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any, Callable

import jax.numpy as jnp

from rgbnir_jax.contract import CLEAN_KEYS
from rgbnir_jax.fusion.learned import image_fusion_forward
from rgbnir_jax.checkpoint import describe_checkpoint, read_state_dict
from rgbnir_jax.inference.loading import hsvnet_from_raft_stereo, is_raft_stereo_state, load_variables
from rgbnir_jax.models.refinement import stereo_forward
from rgbnir_jax.inference.registry import model_kind
from rgbnir_jax.ops import Kernels, kernel_set
from rgbnir_jax.training import losses
from rgbnir_jax.training.config import architecture, hsvnet_architecture

__all__ = ["Task", "TASKS_BY_KIND", "make_task", "resolve_machine_settings", "machine_record", "build", "hsvnet_start",
           "real_frames"]


@dataclasses.dataclass(frozen=True)
class Task:
    init_variables: Callable[[], Any]  # () -> {'params': ..., 'batch_stats': ...}
    loss_fn: Callable  # (params, model_state, batch, key) -> (loss, metrics)
    kernels: Kernels  # the resolved kernel set and precision the networks compute with


def real_frames(batch):
    """(B,) bool, the captured frames of a batch (its `real` marker; the LiDAR flag alone would miss the
    frames supervised by pseudo ground truth)."""
    return batch["real"]


# what a resolved config written before these keys existed trained with (its loss had no other form)
_EARLIER = {"lidar_predictions": "sequence", "photometric_rule": "l1_heavy", "disparity_predictions": "sequence"}


def loss_form(section, key: str):
    """`section[key]` of a config's loss choices, or for a config written before the key existed, its form then."""
    return section.get(key, _EARLIER[key])


def _supervised(preds, batch, cfg, key, *, left=None, right=None, dense_predictions: str = "sequence"):
    """Dense sequence loss (+ LiDAR loss on `lidar` samples, + photometric warp auxiliary) of (n, B, H, W).

    `dense_predictions`: the dense term scores every prediction ("sequence", weighted by `loss.weighting`) or
    the last ("last").  The LiDAR term scores the last prediction (`loss.lidar_predictions = "last"`, the
    paper's L_lidar on d_n) or every one ("sequence").  The photometric term warps `right` to `left` (the images
    it is given, (B, H, W, C)) by the last prediction with `loss.photometric_rule`'s weights, over the real
    frames only (`loss.photometric_samples = "real"`, the paper) or every sample."""
    lidar = batch["lidar"][:, None, None]
    valid = batch["valid"]
    scored = preds[-1:] if dense_predictions == "last" else preds
    dense = losses.sequence_loss(scored, batch["disparity"], valid & ~lidar, gamma=cfg.loss.gamma,
                                 max_disparity=cfg.loss.max_disparity, weighting=cfg.loss.weighting)
    parts = {"sequence_loss": dense}
    loss = dense
    if cfg.loss.lidar_weight > 0:
        points = dict(radius=cfg.loss.lidar_radius, max_points=cfg.loss.lidar_max_points, key=key)  # fresh per step
        args = (batch["disparity"], valid & lidar, batch["fx"], batch["baseline_m"])
        if loss_form(cfg.loss, "lidar_predictions") == "last":
            lid = losses.lidar_loss(preds[-1], *args, **points)
        else:
            lid = losses.lidar_sequence_loss(preds, *args, gamma=cfg.loss.gamma, weighting=cfg.loss.weighting, **points)
        parts["lidar_loss"] = lid
        loss = loss + cfg.loss.lidar_weight * lid
    if cfg.loss.photometric_weight > 0:
        samples = real_frames(batch) if cfg.loss.photometric_samples == "real" else None
        l1_weight, ssim_weight = losses.WARP_RULES[loss_form(cfg.loss, "photometric_rule")]
        photo = losses.photometric_warp_loss(preds[-1], left, right, samples=samples, l1_weight=l1_weight,
                                             ssim_weight=ssim_weight)
        parts["photometric_loss"] = photo
        loss = loss + cfg.loss.photometric_weight * photo
    metrics = losses.disparity_metrics(preds[-1], batch["disparity"], valid, max_disparity=cfg.loss.max_disparity)
    return loss, {**parts, **metrics}


def _as_rgb(x):
    return jnp.broadcast_to(x, x.shape[:3] + (3,)).astype(jnp.float32)


def raft_stereo_task(cfg, kernels: Kernels) -> Task:
    """RAFT-Stereo fine-tuning on `cfg.raft_stereo.modality` ('rgb' or 'nir', NIR repeated to 3 channels)."""
    arch = architecture(cfg)
    model = build("raft_stereo", arch, cfg, kernels)
    modality = cfg.raft_stereo.modality

    def init():
        return load_variables("raft_stereo", cfg.init_checkpoint or None, arch, seed=cfg.seed)[1]

    def loss_fn(params, model_state, batch, key):
        left, right = _as_rgb(batch[f"{modality}_left"]), _as_rgb(batch[f"{modality}_right"])
        _, flow = stereo_forward(model, {"params": params, **model_state}, (left, right), cfg.train_iters,
                                 all_predictions=True)
        return _supervised(-flow.astype(jnp.float32), batch, cfg, key, left=left, right=right)

    return Task(init, loss_fn, kernels)


def feature_fusion_task(cfg, kernels: Kernels) -> Task:
    """The paper's feature-fusion stereo network on RGB and NIR stereo pairs."""
    arch = architecture(cfg)
    model = build("feature_fusion", arch, cfg, kernels, fusion_stats=cfg.feature_fusion.fusion_stats,
                  per_image_encoder=cfg.memory.per_image_encoder, remat_fusion=cfg.memory.remat_fusion)

    def init():
        return load_variables("feature_fusion", cfg.init_checkpoint or None, arch, seed=cfg.seed)[1]

    def loss_fn(params, model_state, batch, key):
        images = tuple(batch[k].astype(jnp.float32) for k in ("rgb_left", "rgb_right", "nir_left", "nir_right"))
        _, flow = stereo_forward(model, {"params": params, **model_state}, images, cfg.train_iters,
                                 all_predictions=True)
        left, right = images[:2]
        if cfg.loss.photometric_modality == "rgbnir":  # RGB and NIR as 4 channels, as the release's SelfLoss
            left, right = (jnp.concatenate(pair, -1) for pair in ((images[0], images[2]), (images[1], images[3])))
        return _supervised(-flow.astype(jnp.float32), batch, cfg, key, left=left, right=right)

    return Task(init, loss_fn, kernels)


def hsvnet_start(cfg):
    """HSVNet's starting variables for `cfg.image_fusion.start`, in the architecture of
    `cfg.image_fusion.encoder_norm` (`hsvnet_architecture`).

    "raft_fnet" (the paper, Sec. 4.1 and the supplement): the encoder's convolutions from the `fnet` of
    `init_checkpoint`, or when that is empty of `image_fusion.stereo_checkpoint`, a RAFT-Stereo checkpoint of
    any source kind; with `encoder_norm="instance"` the encoder is then `fnet` itself, with "batch" its batch
    norms start fresh; the rest fresh (seed `cfg.seed`).  "checkpoint": `load_image_fusion_model(init_checkpoint)`
    (a whole HSVNet such as the release's `model_image_fusion.pth`, or fresh when empty); its encoder's
    normalisation must be the config's.  Says on stderr where each part came from.
    """
    section = cfg.image_fusion
    config = hsvnet_architecture(cfg)
    if section.start == "checkpoint" and not cfg.init_checkpoint:
        return load_variables("image_fusion", None, config, seed=cfg.seed)[1]
    if section.start == "checkpoint":
        found, variables = load_variables("image_fusion", cfg.init_checkpoint, seed=cfg.seed)
        if found != config:
            raise ValueError(f"config.image_fusion.encoder_norm={config.encoder_norm!r}, but {cfg.init_checkpoint} "
                             f"holds a {found.encoder_norm}-norm encoder: set "
                             f"--config.image_fusion.encoder_norm={found.encoder_norm}")
        return variables
    source = cfg.init_checkpoint or section.stereo_checkpoint
    if not source:
        raise ValueError("config.image_fusion.start='raft_fnet' needs a RAFT-Stereo checkpoint: set "
                         "config.init_checkpoint or config.image_fusion.stereo_checkpoint")
    state = read_state_dict(source)
    if not is_raft_stereo_state(state):
        raise ValueError(f"config.image_fusion.start='raft_fnet': {source} is not a RAFT-Stereo checkpoint "
                         "(it looks like " + describe_checkpoint(state) + "); use start='checkpoint' for an HSVNet")
    variables, copied = hsvnet_from_raft_stereo(state, seed=cfg.seed, config=config)
    fresh = ("the encoder's batch norms, " if config.encoder_norm == "batch" else "") + "fusion and channel_reduction"
    print(f"image_fusion: HSVNet encoder ({config.encoder_norm} norm) convolutions ({len(copied)} tensors, "
          f"encoder.* <- fnet.*) from {source}; {fresh} fresh (seed {cfg.seed})", file=sys.stderr)
    return variables


def image_fusion_task(cfg, kernels: Kernels) -> Task:
    """HSVNet: `image_weight` x the photometric loss (`image_fusion.photometric`'s rule) of the fused rendered
    image to the clean RGB it was rendered from (left view, or both: `image_fusion.photometric_views`) plus
    `disparity_weight` x the disparity loss of a frozen RAFT-Stereo run on the fused pair, on its last
    prediction (`image_fusion.disparity_predictions = "last"`, the paper's L_gt) or every one ("sequence").
    Captured frames (`image_fusion.real_frames`) have no clean RGB: the photometric term leaves them out and
    their disparity term is their supervision's (LiDAR loss or pseudo ground truth, `_supervised`).
    Parameters live under `fusion/...` and `stereo/...`."""
    section = cfg.image_fusion
    dense_predictions = loss_form(section, "disparity_predictions")
    all_predictions = dense_predictions == "sequence" or (
        cfg.loss.lidar_weight > 0 and loss_form(cfg.loss, "lidar_predictions") == "sequence")
    real = bool(section.get("real_frames", False))
    fusion = build("image_fusion", hsvnet_architecture(cfg), cfg, kernels, fusion_stats=section.fusion_stats)
    arch = architecture(cfg)
    stereo = build("raft_stereo", arch, cfg, kernels)

    def init():
        f = hsvnet_start(cfg)
        s = load_variables("raft_stereo", section.stereo_checkpoint or None, arch, seed=cfg.seed + 1)[1]
        return {c: {"fusion": f.get(c, {}), "stereo": s.get(c, {})} for c in set(f) | set(s)}

    def loss_fn(params, model_state, batch, key):
        fv = {"params": params["fusion"], **{c: v["fusion"] for c, v in model_state.items()}}
        sv = {"params": params["stereo"], **{c: v["stereo"] for c, v in model_state.items()}}
        both = lambda keys: jnp.concatenate([batch[k] for k in keys], 0).astype(jnp.float32)
        b = batch["rgb_left"].shape[0]
        # the rendered (relit, noisy) pair in, the clean RGB it was rendered from as the target (Sec. 4.1);
        # the stereo pair is fused in one batch, as the release does
        fused = image_fusion_forward(fusion, fv, both(("rgb_left", "rgb_right")), both(("nir_left", "nir_right")))
        # the release's loss covers the left view only (ddp_hsv_color.py: its right-view term is a statement of
        # its own, discarded); the fused batch is [left_0..left_{b-1}, right_0..right_{b-1}]
        views = slice(None) if section.photometric_views == "both" else slice(0, b)
        targets = jnp.concatenate([~real_frames(batch)] * 2)[views] if real else None  # rows with a clean RGB
        photo = losses.image_fusion_loss(fused[views], both(CLEAN_KEYS)[views], rule=section.photometric,
                                         samples=targets)
        _, flow = stereo_forward(stereo, sv, (fused[:b], fused[b:]), cfg.train_iters, all_predictions=all_predictions)
        preds = -flow.astype(jnp.float32)
        disp_loss, metrics = _supervised(preds if all_predictions else preds[None], batch, cfg, key,
                                         dense_predictions=dense_predictions)
        loss = section.image_weight * photo + section.disparity_weight * disp_loss
        return loss, {**metrics, "image_loss": photo, "disparity_loss": disp_loss}

    return Task(init, loss_fn, kernels)


def build(kind: str, arch: Any, cfg, kernels: Kernels, **options):
    """The flax module of `kind` with the run's resolved `kernels` (its precision included; for the networks
    with a frozen full-resolution encoder also `cfg.memory.stem_dtype`)."""
    if kind != "raft_stereo":
        options["stem_dtype"] = jnp.float32 if cfg.memory.stem_dtype == "float32" else kernels.dtype
    return model_kind(kind).module_with(arch, kernels, **options)


def machine_record(kernels: Kernels) -> dict:
    """What a run computes with, as the trainer prints it and `run.json` records it."""
    return {"compute_dtype": kernels.dtype.name, "kernels": kernels.name, "kernel_formulation": kernels.formulation}


def resolve_machine_settings(cfg) -> Kernels:
    """The run's kernel set in its precision, `kernel_set(cfg.kernels, cfg.compute_dtype)`, with both
    settings written back into `cfg` as the concrete values ("auto" -> e.g. "cpu", "bfloat16"); says on
    stderr what the machine got."""
    asked = {"compute_dtype": cfg.compute_dtype, "kernels": cfg.kernels}
    kernels = kernel_set(cfg.kernels, cfg.compute_dtype)
    got = machine_record(kernels)
    cfg.compute_dtype, cfg.kernels = got["compute_dtype"], got["kernels"]
    note = {key: " (auto)" if value == "auto" else "" for key, value in asked.items()}
    print(f"{cfg.task}: compute_dtype {got['compute_dtype']}{note['compute_dtype']}, kernels {got['kernels']}"
          f"{note['kernels']} ({got['kernel_formulation']})", file=sys.stderr)
    return kernels


# The task that trains each model kind (`rgbnir_jax.inference.registry.KINDS`): what `make_task` runs.
TASKS_BY_KIND = {"raft_stereo": raft_stereo_task, "feature_fusion": feature_fusion_task,
                 "image_fusion": image_fusion_task}


def make_task(cfg) -> Task:
    """The task of a validated config (`rgbnir_jax.training.config.validate`), from `TASKS_BY_KIND`, its
    networks computing with `resolve_machine_settings(cfg)` (which makes `cfg`'s "auto" settings concrete)."""
    kernels = resolve_machine_settings(cfg)
    return TASKS_BY_KIND[cfg.task](cfg, kernels)
