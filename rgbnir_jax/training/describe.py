"""A config's training in words, what `train.py --check` prints: the data pipeline's steps in order
(`describe_pipeline`) and the loss's terms with their forms and weights (`describe_loss`)."""

from __future__ import annotations

from rgbnir_jax.data import detect_format
from rgbnir_jax.data.errors import DataError
from rgbnir_jax.data.sceneflow import PAPER_SUBSETS
from rgbnir_jax.training import losses
from rgbnir_jax.training.data import pipeline_options, render_policy, vertical_crop_subsets
from rgbnir_jax.training.tasks import loss_form

__all__ = ["describe_pipeline", "describe_loss"]


def describe_pipeline(data_cfg) -> list[str]:
    """The training pipeline's steps in order, one line each (what `train.py --check` prints)."""
    opts = pipeline_options(data_cfg)
    mixed = data_cfg.get("mixed") or []
    first = [data_cfg.train] if not mixed or data_cfg.first_epochs else []  # 0 passes: `train` is never read
    steps = ["source: " + ", ".join(_describe_source(s) for s in [*first, *mixed])]
    if mixed:
        mix = ("shuffled passes over the concatenation (the release's)" if data_cfg.get("mix") == "concat"
               else "drawn by weight " + ":".join(f"{s.weight:g}" for s in mixed))
        steps.append(f"schedule: {data_cfg.first_epochs} epoch(s) of the first, then the others {mix}" if first
                     else f"schedule: the sources {mix}")
    steps.append("render: " + render_policy(data_cfg).describe())
    steps.append("shuffle" if data_cfg.shuffle else "in order")
    if opts["disparity_shift"]:
        steps.append("disparity shift of synthetic frames, 8-16 px, the clean RGB with the inputs (the release's "
                     "inputs_disparity_shift)")
    subsets = vertical_crop_subsets(data_cfg)
    if subsets != ():
        which = "every frame" if subsets is None else "SceneFlow " + ", ".join(subsets) + " frames"
        steps.append(f"vertical crop-resize of {which}, the top two thirds stretched (360 of 540 rows: the "
                     "release's, for Driving)")
    if data_cfg.get("crop_mode", "random") == "centre":
        steps.append(f"centre crop / pad to {tuple(data_cfg.crop)} (the release's img_pad_np)")
    else:
        steps.append(f"random crop {tuple(data_cfg.crop)}")
    if opts["augment"]:
        steps.append("vertical flip, per-modality brightness/contrast/gamma jitter (this project's; not the paper's)")
    if opts["color_augment"]:
        steps.append("RGB colour jitter, one draw per pair or per view in 20 % (RAFT-Stereo's), random grayscale "
                     "and channel gains (data/color_augment.py)")
    return steps


def _describe_source(spec) -> str:
    if spec.kind == "procedural":
        what = "rendered" if spec.render else "not rendered (NIR = luminance)"
        rig = ", the rig's geometry" if spec.get("geometry", "toy") == "rig" else ""
        rig += ", world-like" if spec.get("style", "planar") == "world" else ""
        return f"procedural scenes ({spec.num_scenes}, {spec.height} x {spec.width}{rig}, {what})"
    try:  # --check reads no data: a folder that is not there is described as either layout
        layout = detect_format(spec.root)
    except DataError:
        layout = None
    parts = [f"SceneFlow subsets {'+'.join(spec.get('subsets', PAPER_SUBSETS))}"] if layout in (None, "sceneflow") \
        else []
    if spec.get("lidar"):
        parts.append("every frame: its LiDAR points, LiDAR loss")
    elif layout in (None, "released"):
        pseudo = spec.get("supervision") == "pseudo"
        parts.append("real frames: " + ("BPNet pseudo ground truth, sequence loss" if pseudo
                                        else "their LiDAR points, LiDAR loss"))
    if float(spec.get("fraction", 1.0)) != 1.0:
        parts.append(f"first {float(spec.fraction):g}")
    return f"folder {spec.root}" + (f" ({'; '.join(parts)})" if parts else "")


def _scored(predictions: str, weighting: str, gamma: float) -> str:
    if predictions == "last":
        return "the last prediction"
    rule = f"{gamma:g}^(n - i - 1)" if weighting == "paper" else f"{gamma:g}^(15 (n - i - 1) / (n - 1))"
    return f"every prediction, weights {rule}"


def describe_loss(config) -> list[str]:
    """The terms of `config`'s loss (`rgbnir_jax.training.tasks`), one line each: which predictions and samples
    each scores, its rule and its weight."""
    loss = config.loss
    gamma, weighting = float(loss.gamma), loss.weighting
    lines = []
    if config.task == "image_fusion":
        section = config.image_fusion
        l1, dssim = losses.PHOTOMETRIC_RULES[section.photometric]
        views = "both views" if section.photometric_views == "both" else "the left view"
        real = ", captured frames left out" if section.get("real_frames", False) else ""
        lines.append(f"image: {section.image_weight:g} x ({l1:g} L1 + {dssim:g} DSSIM) of the fused image to the clean "
                     f"RGB, {views} ({section.photometric} rule){real}")
        dense = loss_form(section, "disparity_predictions")
        lines.append(f"disparity: {section.disparity_weight:g} x L1 through the frozen RAFT-Stereo, "
                     f"{_scored(dense, weighting, gamma)}")
    else:
        lines.append(f"disparity: L1 on dense ground truth, {_scored('sequence', weighting, gamma)}")
    if loss.lidar_weight > 0:
        r = int(loss.lidar_radius)
        lines.append(f"LiDAR: {loss.lidar_weight:g} x depth L1 (fx B / d) in a {2 * r + 1} x {2 * r + 1} box around "
                     f"at most {int(loss.lidar_max_points)} points per frame, "
                     f"{_scored(loss_form(loss, 'lidar_predictions'), weighting, gamma)}")
    if loss.photometric_weight > 0 and config.task != "image_fusion":
        rule = loss_form(loss, "photometric_rule")
        l1, dssim = losses.WARP_RULES[rule]
        samples = "real frames only" if loss.photometric_samples == "real" else "every frame"
        lines.append(f"photometric warp: {loss.photometric_weight:g} x ({l1:g} L1 + {dssim:g} DSSIM) of the "
                     f"{loss.photometric_modality.upper()} pair warped by the last prediction ({rule} rule), {samples}")
    return lines
