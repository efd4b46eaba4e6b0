"""`load_stereo_model`, `load_feature_fusion_model`, `load_image_fusion_model`: one source dispatch for all.

Every source becomes a state dict under the reference's key names (`rgbnir_jax.checkpoint.read_state_dict`:
a `.pth` of the reference or the release (needs the `torch` extra), `.npz`, `.safetensors`, an orbax
directory written by `model.save`, a mapping name -> array with or without `module.`), or None for fresh
(random) weights drawn with each layer's declared initialiser (`rgbnir_jax.models.init`), with a
`RandomWeightsWarning`.  The configuration is
guessed from the tensors when not given, and the feature-fusion model starts from a RAFT-Stereo checkpoint of
any kind of source, as the paper's training does; so does HSVNet's encoder (from the checkpoint's `fnet`,
`hsvnet_from_raft_stereo`).
"""

from __future__ import annotations

import functools
import os
import pathlib
import warnings
from typing import Any, Mapping

import jax
import jax.numpy as jnp

from rgbnir_jax.checkpoint import (checkpoint_kind, path_names, read_metadata, read_state_dict, state_dict_to_variables,
                                   strip_module_prefix, to_flax_array, torch_key)
from rgbnir_jax.checkpoint.detect import is_realtime_raft_stereo
from rgbnir_jax.contract import parse_compute_dtype
from rgbnir_jax.inference.models import FeatureFusionModel, ImageFusionModel, RandomWeightsWarning, StereoModel
from rgbnir_jax.inference.programs import check_config
from rgbnir_jax.models.config import FeatureFusionConfig, HSVNetConfig, RAFTStereoConfig
from rgbnir_jax.models.init import fresh_variables, unboxed_shapes
from rgbnir_jax.inference.registry import model_kind
from rgbnir_jax.ops import XLA

Source = str | os.PathLike | Mapping[str, Any] | None

# Small models trained on the project's procedural data (configs/demo_*.py), committed with the repository:
# what `rgbnir-stereo` and `python eval.py` use when no weights are given.  Not the paper's weights.
DEMO_DIR = pathlib.Path(__file__).resolve().parents[2] / "checkpoints" / "demo"
DEMO_WEIGHTS = {"raft_stereo": DEMO_DIR / "raft_stereo.npz", "feature_fusion": DEMO_DIR / "feature_fusion.npz",
                "image_fusion": DEMO_DIR / "image_fusion.npz"}


@functools.lru_cache(maxsize=16)
def declared_shapes(kind: str, config: Any) -> Any:
    """The variables' structure of a model, with each leaf's declared initialiser (nothing computed)."""
    size = 32 if config is None else 2 ** (config.n_downsample + 3)
    rgb = jax.ShapeDtypeStruct((1, size, size, 3), jnp.float32)  # shapes only: eval_shape computes nothing
    nir = jax.ShapeDtypeStruct((1, size, size, 1), jnp.float32)
    images = {"raft_stereo": (rgb, rgb), "feature_fusion": (rgb, rgb, nir, nir), "image_fusion": (rgb, nir)}
    key = jax.ShapeDtypeStruct((2,), jnp.uint32)  # a key's shape: a concrete key would be a program to run
    return jax.eval_shape(model_kind(kind).module_with(config, XLA).init, key, *images[kind])


def variable_shapes(kind: str, config: Any) -> Any:
    """The variables' structure (`jax.ShapeDtypeStruct` leaves) of a model: what checkpoints are read into."""
    return unboxed_shapes(declared_shapes(kind, config))


def unused_reference_prefixes(config: Any) -> tuple[str, ...]:
    """Modules the reference builds (and saves) whatever `n_gru_layers` is, but never runs with fewer levels
    (none for HSVNet)."""
    prefixes = []
    if not isinstance(config, RAFTStereoConfig):
        return ()
    if config.n_gru_layers < 3:
        prefixes += ["cnet.layer5.", "cnet.outputs32.", "update_block.gru32."]
    if config.n_gru_layers < 2:
        prefixes += ["cnet.layer4.", "cnet.outputs16.", "update_block.gru16."]
    return tuple(prefixes)


def guess_stereo_config(state: Mapping[str, Any]) -> RAFTStereoConfig:
    """The released RAFT-Stereo configuration a state dict was saved from: realtime if it has a shared backbone."""
    return RAFTStereoConfig.realtime() if is_realtime_raft_stereo(state) else RAFTStereoConfig()


def is_raft_stereo_state(state: Mapping[str, Any]) -> bool:
    """A plain RAFT-Stereo checkpoint: a context encoder with its stem, no other model's modules
    (`rgbnir_jax.checkpoint.detect`)."""
    return checkpoint_kind(state) == "raft_stereo"


def guess_feature_fusion_config(state: Mapping[str, Any]) -> FeatureFusionConfig:
    """The configuration a release state dict implies: fusion kind and whether NIR has its own encoder.

    AFF and bAFF have the same tensors; bAFF (the released fusion) is assumed.  The parameter-free fusions
    (add, mul, weight) leave no trace, so a state dict without fusion tensors needs an explicit config.
    A RAFT-Stereo state dict (the training start) gives the default configuration.
    """
    keys = strip_module_prefix(state)
    if is_raft_stereo_state(keys):
        return FeatureFusionConfig()
    if any(k.startswith("fusion.attention_1.") for k in keys):
        fusion = "iAFF"
    elif any(k.startswith("fusion.attention_rgb.") for k in keys):
        fusion = "bAFF"
    elif "fusion.conv1.weight" in keys:
        fusion = "ConCat"
    else:
        raise ValueError("the state dict holds no fusion tensors (a parameter-free fusion: add, mul or weight?); "
                         "pass config=FeatureFusionConfig(fusion=...)")
    return FeatureFusionConfig(fusion=fusion, shared_fusion=not any(k.startswith("fnet_nir.") for k in keys))


def from_raft_stereo(state: Mapping[str, Any], config: FeatureFusionConfig, seed: int = 0):
    """Start the feature-fusion model from a RAFT-Stereo state dict, as the paper's training does.

    Like the release's `load_state_dict(strict=False)`, every tensor whose name and shape the fusion model
    shares is copied: `fnet`, `update_block` (motion encoder, GRUs, flow and mask heads), `context_zqr_convs`
    and the context heads `cnet.layer4/5`, `cnet.outputs*`; the fusion, `conv_pyramid` and `fnet_nir` keep
    their fresh initialisation.  Returns `(variables, copied_keys)`.
    """
    state = strip_module_prefix(state)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(
        fresh_variables(declared_shapes("feature_fusion", config), seed))
    out, copied = [], []
    for path, value in leaves:
        names = path_names(path)
        key = torch_key(names)
        try:
            out.append(jax.device_put(to_flax_array(state[key], names[-1], value.shape)))
            copied.append(key)
        except (KeyError, ValueError):
            out.append(value)
    return jax.tree_util.tree_unflatten(treedef, out), copied


def guess_image_fusion_config(state: Mapping[str, Any]) -> HSVNetConfig:
    """The `HSVNetConfig` a state dict implies: "batch" when it holds the encoder's batch norms (the release's
    `model_image_fusion.pth`, the demo weights), else "instance" (the default; a RAFT-Stereo state dict,
    HSVNet's start from its `fnet`, too)."""
    keys = strip_module_prefix(state)
    return HSVNetConfig(encoder_norm="batch" if "encoder.norm1.running_mean" in keys else "instance")


def fnet_keys_for_hsvnet(config: HSVNetConfig | None = None) -> dict[str, str]:
    """HSVNet parameter -> RAFT-Stereo tensor it starts from: `encoder.X` <- `fnet.X`.

    HSVNet's encoder is `BasicEncoder(downsample=2, output_dim=256)`, RAFT-Stereo's `fnet = BasicEncoder(
    output_dim=256, norm_fn="instance", downsample=2)` (core/raft_stereo.py): their 16 convolutions (`conv1` 7x7
    3->64, `layer{1,2,3}.{0,1}.conv{1,2}`, `layer{2,3}.0.downsample.0` 1x1, `conv2` 1x1 128->256; weight and bias
    each) share names and shapes.  `fnet`'s InstanceNorm2d layers have no affine parameters (PyTorch's
    default, as core/extractor.py builds them), so nothing else of `fnet` exists to copy.  With
    `encoder_norm="instance"` (the default, `HSVNetConfig`) those 32 tensors are the whole encoder; with "batch"
    (the release's class) its batch norms (`norm1`, `*.norm{1,2,3}`: scale, bias, running mean and variance)
    have nothing to come from and start fresh, an identity map, so that encoder does not compute `fnet`'s
    features.
    """
    leaves = jax.tree_util.tree_flatten_with_path(variable_shapes("image_fusion", config or HSVNetConfig()))[0]
    keys = [torch_key(path_names(path)) for path, _ in leaves]
    return {k: "fnet." + k[len("encoder."):] for k in keys
            if k.startswith("encoder.") and k.rsplit(".", 1)[-1] in ("weight", "bias")
            and k.rsplit(".", 2)[-2].startswith(("conv", "0"))}


def hsvnet_from_raft_stereo(state: Mapping[str, Any], seed: int = 0,
                            config: HSVNetConfig | None = None) -> tuple[Any, dict[str, str]]:
    """HSVNet started as the paper starts it (Sec. 4.1 and the supplement): its encoder from a RAFT-Stereo
    checkpoint's `fnet`.

    The encoder's convolutions are copied from `fnet` (`fnet_keys_for_hsvnet`); `fusion` and
    `channel_reduction` keep the fresh initialisation of `seed`.  With `config.encoder_norm="instance"` (the
    default: the paper's encoder table) the encoder then is `fnet` and computes its features; with "batch" (the
    release's class) its batch norms start fresh.  `fnet` must come from an `n_downsample = 2` model (the
    released standard checkpoints) for its strides to be HSVNet's; the shapes do not tell.  Returns
    `(variables, copied)`, `copied` mapping each loaded HSVNet key to its RAFT-Stereo key.  Raises ValueError
    when `state` has no `fnet` (the realtime model's shared backbone).
    """
    config = config or HSVNetConfig()
    state = strip_module_prefix(state)
    wanted = fnet_keys_for_hsvnet(config)
    absent = [raft for raft in wanted.values() if raft not in state]
    if absent:
        raise ValueError(f"state: no RAFT-Stereo fnet to start HSVNet's encoder from ({len(absent)} of "
                         f"{len(wanted)} fnet tensors missing, e.g. {absent[0]}; the realtime checkpoint has none)")
    leaves, treedef = jax.tree_util.tree_flatten_with_path(
        fresh_variables(declared_shapes("image_fusion", config), seed))
    out, copied = [], {}
    for path, value in leaves:
        names = path_names(path)
        key = torch_key(names)
        if key in wanted:
            try:
                value = jax.device_put(to_flax_array(state[wanted[key]], names[-1], value.shape))
            except ValueError as err:
                raise ValueError(f"state: {wanted[key]} cannot start {key}: {err}") from None
            copied[key] = wanted[key]
        out.append(value)
    return jax.tree_util.tree_unflatten(treedef, out), copied


def read_source(kind: str, source: Source, config: Any = None) -> tuple[Any, dict | None]:
    """`(config, state)` of a model `kind`: the source's tensors as read (None for no source; a stored digest
    checked) and the architecture (`config`, else the one a saved file records, else guessed from the
    tensors, else the default), checked against `kind`.  Nothing is traced: the tensors are not yet matched
    with the model's variables (`load_variables` does that)."""
    guess = {"raft_stereo": guess_stereo_config, "feature_fusion": guess_feature_fusion_config,
             "image_fusion": guess_image_fusion_config}[kind]
    state = None if source is None else read_state_dict(source)
    stored = read_metadata(source)
    saved = stored.get("config") if stored.get("kind") == kind else None
    if kind == "image_fusion" and stored.get("kind") == kind:
        saved = {"encoder_norm": "batch", **(saved or {})}  # saved before the field: the batch-norm encoder
    if config is None and saved is not None:
        try:
            config = model_kind(kind).config_type(**saved)  # the architecture `model.save` wrote
        except (TypeError, ValueError) as err:
            raise ValueError(f"checkpoint {source}: its stored architecture does not fit "
                             f"{model_kind(kind).config_type.__name__} ({err}); pass config= explicitly") from err
    elif config is None and state is not None:
        config = guess(state)
    elif config is None:
        config = model_kind(kind).config_type()
    return check_config(kind, config), state


def load_variables(kind: str, source: Source, config: Any = None, *, seed: int = 0) -> tuple[Any, Any]:
    """`(config, variables)` of a model `kind` from any source (see the module doc); the one dispatch."""
    config, state = read_source(kind, source, config)
    shapes = declared_shapes(kind, config)
    if state is None:
        warnings.warn(f"{kind} model with random weights (source=None, seed={seed}): its outputs mean "
                      "nothing until it is trained or loaded from a checkpoint", RandomWeightsWarning, stacklevel=3)
        return config, fresh_variables(shapes, seed)
    if kind == "feature_fusion" and is_raft_stereo_state(state):
        return config, from_raft_stereo(state, config, seed)[0]
    if kind == "image_fusion" and is_raft_stereo_state(state):
        return config, hsvnet_from_raft_stereo(state, seed, config)[0]
    what = "state dict" if isinstance(source, Mapping) else f"checkpoint {source}"
    variables, _ = state_dict_to_variables(state, variable_shapes(kind, config), what=what,
                                           ignore_prefixes=unused_reference_prefixes(config))
    return config, jax.device_put(variables)  # a plain copy: jnp.asarray would compile a program per shape


def load_stereo_model(source: Source = None, config: RAFTStereoConfig | None = None,
                      compute_dtype: Any = "float32", *, seed: int = 0, kernels: str = "auto") -> StereoModel:
    """RAFT-Stereo ready for `disparity(left, right)`.

    Args:
      source: any checkpoint source (module doc), e.g. the reference's `raftstereo-middlebury.pth`.
      config: the architecture; by default the released standard one, or the realtime one when the
        checkpoint has the realtime model's shared backbone.
      compute_dtype: 'float32', 'bfloat16' or 'auto' (bfloat16 where it is faster: an accelerator, a CPU
        with AMX or AMD Zen 5).  kernels: 'auto', 'xla' or 'cpu' (`rgbnir_jax.ops`; the same values either way).
    Raises:
      CheckpointMismatchError (a ValueError): the tensors do not fit `config` (counts, the first keys, and
        which model the checkpoint looks like).
    """
    parse_compute_dtype(compute_dtype)  # bad arguments fail before any work
    return StereoModel(*load_variables("raft_stereo", source, config, seed=seed), compute_dtype, kernels=kernels)


def load_feature_fusion_model(source: Source = None, config: FeatureFusionConfig | None = None,
                              compute_dtype: Any = "float32", *, seed: int = 0,
                              fusion_stats: str = "batch", kernels: str = "auto") -> FeatureFusionModel:
    """The RGB-NIR feature-fusion stereo model ready for `disparity(rgb_l, rgb_r, nir_l, nir_r)`.

    Args:
      source: any checkpoint source, e.g. the release's `model_feature_fusion.pth`; a RAFT-Stereo checkpoint
        (detected by its context stem) starts the model as `from_raft_stereo` describes.
      config: the architecture; by default guessed from the state dict (defaults: bAFF, schedule fusion, nir).
      compute_dtype, kernels: see `load_stereo_model`.  fusion_stats: see `FeatureFusionModel`.
    """
    parse_compute_dtype(compute_dtype)
    config, variables = load_variables("feature_fusion", source, config, seed=seed)
    return FeatureFusionModel(config, variables, compute_dtype, fusion_stats=fusion_stats, kernels=kernels)


def load_image_fusion_model(source: Source = None, compute_dtype: Any = "float32", *, seed: int = 0,
                            fusion_stats: str = "batch", border: str = "release",
                            release_crop: bool = True, kernels: str = "auto",
                            config: HSVNetConfig | None = None) -> ImageFusionModel:
    """HSVNet ready for `fuse(rgb, nir)` -> (N, H, W, 3) float32 in 0..255.

    Args:
      source: any checkpoint source, e.g. the release's `model_image_fusion.pth`; None for fresh weights; a
        RAFT-Stereo checkpoint (detected by its context stem) starts HSVNet's encoder from its `fnet`, the rest
        fresh (`hsvnet_from_raft_stereo`: the paper's start).
      config: the architecture (`HSVNetConfig`); by default the one a saved file records (files saved before
        the field, like the demo weights: `encoder_norm="batch"`), else "batch" when the tensors hold the
        encoder's batch norms (the release's file), else the default "instance" (fresh weights, a RAFT-Stereo
        start).
      compute_dtype: 'float32', 'bfloat16' or 'auto' (the HSV blend and the guided filter stay float32).
      kernels: see `load_stereo_model`.
      fusion_stats, border, release_crop: see `ImageFusionModel`.
    """
    parse_compute_dtype(compute_dtype)
    config, variables = load_variables("image_fusion", source, config, seed=seed)
    return ImageFusionModel(variables, compute_dtype, fusion_stats=fusion_stats, border=border,
                            release_crop=release_crop, kernels=kernels, config=config)
