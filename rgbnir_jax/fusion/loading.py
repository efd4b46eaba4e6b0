"""`load_feature_fusion_model` and `load_image_fusion_model`: the paper's models from any checkpoint source.

Sources: the release's `.pth` (a dict with `model_state_dict`, keys without `module.`; needs the `torch`
extra), `.npz` (keys may carry the fixtures' `state_dict/` prefix), `.safetensors`, an orbax directory
written by `.save`, a mapping name -> array under the released key names, or None (fresh weights).
"""

from __future__ import annotations

import functools
import os
import pathlib
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from rgbnir_jax.checkpoint.convert import (_to_flax, _path_names, state_dict_to_variables,
                                           strip_module_prefix, torch_key)
from rgbnir_jax.checkpoint.sources import read_state_dict, restore_variables
from rgbnir_jax.feature_fusion_config import FeatureFusionConfig
from rgbnir_jax.fusion.api import FeatureFusionModel, ImageFusionModel, _check_stats
from rgbnir_jax.fusion.guided_filter import BORDERS
from rgbnir_jax.fusion.image_fusion import HSVNet
from rgbnir_jax.loading import unused_reference_prefixes
from rgbnir_jax.models.feature_fusion import RAFTStereoFusion
from rgbnir_jax.validation import parse_compute_dtype

Source = str | os.PathLike | Mapping[str, Any] | None


def _dummy_inputs(config: FeatureFusionConfig):
    size = 2 ** (config.n_downsample + 3)
    rgb = jnp.zeros((1, size, size, 3), jnp.float32)
    nir = jnp.zeros((1, size, size, 1), jnp.float32)
    return rgb, rgb, nir, nir


@functools.lru_cache(maxsize=16)
def feature_fusion_shapes(config: FeatureFusionConfig) -> Any:
    """The variables' structure (ShapeDtypeStruct leaves) of the feature-fusion model for `config`."""
    return jax.eval_shape(RAFTStereoFusion(config).init, jax.random.PRNGKey(0), *_dummy_inputs(config))


def fresh_variables(shapes: Any, seed: int = 0) -> Any:
    """Variables for a shape tree with flax's default initialisers, drawn on the host.

    Kernels: LeCun normal (truncated at 2 sigma, std sqrt(1 / fan_in) before truncation, like
    `nn.initializers.lecun_normal`); biases and BN means 0; scales and BN variances 1.  Equivalent in
    distribution to `model.init`, without compiling the model's forward pass (tens of seconds on a CPU).
    """
    rng = np.random.default_rng(seed)

    def draw(path, spec):
        leaf = _path_names(path)[-1]
        if leaf == "kernel":
            fan_in = int(np.prod(spec.shape[:-1]))
            x = rng.standard_normal(spec.shape)
            while np.any(bad := np.abs(x) > 2):
                x[bad] = rng.standard_normal(int(bad.sum()))
            return jnp.asarray(x * np.sqrt(1.0 / fan_in) / 0.87962566103423978, spec.dtype)
        fill = 1.0 if leaf in ("scale", "var") else 0.0
        return jnp.full(spec.shape, fill, spec.dtype)

    return jax.tree_util.tree_map_with_path(draw, shapes)


def init_feature_fusion_variables(config: FeatureFusionConfig, seed: int = 0) -> Any:
    """Freshly initialised variables (flax default initialisers) for `config`."""
    return fresh_variables(feature_fusion_shapes(config), seed)


def _image_inputs():
    return jnp.zeros((1, 32, 32, 3), jnp.float32), jnp.zeros((1, 32, 32, 1), jnp.float32)


@functools.lru_cache(maxsize=1)
def image_fusion_shapes() -> Any:
    return jax.eval_shape(HSVNet().init, jax.random.PRNGKey(0), *_image_inputs())


def is_raft_stereo_state(state: Mapping[str, Any]) -> bool:
    """A plain RAFT-Stereo checkpoint: a context encoder with its stem and no fusion modules."""
    keys = strip_module_prefix(state)
    return "cnet.conv1.weight" in keys and not any(k.startswith(("fusion.", "conv_pyramid.")) for k in keys)


def guess_feature_fusion_config(state: Mapping[str, Any]) -> FeatureFusionConfig:
    """The configuration a release state dict implies: fusion kind and whether NIR has its own encoder.

    AFF and bAFF have the same tensors; bAFF (the released fusion) is assumed.  The parameter-free fusions
    (add, mul, weight) leave no trace, so a state dict without fusion tensors needs an explicit config.
    """
    keys = strip_module_prefix(state)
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
    """Start the feature-fusion model from a RAFT-Stereo checkpoint, as the paper's training does.

    Like the release's `load_state_dict(strict=False)`, every tensor whose name and shape the fusion model
    shares is copied: `fnet`, `update_block` (motion encoder, GRUs, flow and mask heads), `context_zqr_convs`
    and the context heads `cnet.layer4/5`, `cnet.outputs*`; the fusion, `conv_pyramid` and `fnet_nir` keep
    their fresh initialisation.  Returns `(variables, copied_keys)`.
    """
    state = strip_module_prefix(state)
    fresh = init_feature_fusion_variables(config, seed)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(fresh)
    out, copied = [], []
    for path, value in leaves:
        names = _path_names(path)
        key = torch_key(names)
        if key in state:
            try:
                out.append(jnp.asarray(_to_flax(state[key], names[-1], value.shape)))
                copied.append(key)
                continue
            except ValueError:
                pass
        out.append(value)
    return jax.tree_util.tree_unflatten(treedef, out), copied


def load_feature_fusion_model(source: Source = None, config: FeatureFusionConfig | None = None,
                              compute_dtype: Any = "float32", *, seed: int = 0,
                              fusion_stats: str = "batch") -> FeatureFusionModel:
    """The RGB-NIR feature-fusion stereo model ready for `disparity(rgb_l, rgb_r, nir_l, nir_r)`.

    Args:
      source: see the module doc; a RAFT-Stereo checkpoint (`raftstereo-*.pth`, detected by its context
        stem) starts the model as `from_raft_stereo` describes.
      config: the architecture; by default guessed from the state dict (defaults: bAFF, schedule fusion, nir).
      compute_dtype: 'float32' or 'bfloat16'.
      seed: for freshly initialised parts.
      fusion_stats: 'batch' (the release) or 'sample' (see `rgbnir_jax.fusion.attention`).
    Raises:
      CheckpointMismatchError (a ValueError): missing / unexpected / mis-shaped tensors, listed.
    """
    if config is not None and not isinstance(config, FeatureFusionConfig):
        raise ValueError(f"config must be a FeatureFusionConfig, got {type(config).__name__}")
    parse_compute_dtype(compute_dtype)  # fail on bad arguments before any work
    _check_stats(fusion_stats)
    if source is None:
        config = config or FeatureFusionConfig()
        variables = init_feature_fusion_variables(config, seed)
    elif not isinstance(source, Mapping) and pathlib.Path(source).is_dir():
        config = config or FeatureFusionConfig()
        variables = restore_variables(source, feature_fusion_shapes(config))
    else:
        state = read_state_dict(source)
        if is_raft_stereo_state(state):
            config = config or FeatureFusionConfig()
            variables, _ = from_raft_stereo(state, config, seed)
        else:
            config = config or guess_feature_fusion_config(state)
            what = f"checkpoint {source}" if not isinstance(source, Mapping) else "state dict"
            variables, _ = state_dict_to_variables(state, feature_fusion_shapes(config),
                                                   ignore_prefixes=unused_reference_prefixes(config), what=what)
    variables = jax.tree_util.tree_map(jnp.asarray, variables)
    return FeatureFusionModel(config, variables, compute_dtype, fusion_stats)


def load_image_fusion_model(source: Source = None, compute_dtype: Any = "float32", *, seed: int = 0,
                            fusion_stats: str = "batch", border: str = "release",
                            release_crop: bool = True) -> ImageFusionModel:
    """HSVNet ready for `fuse(rgb, nir)` -> (N, H, W, 3) float32 in 0..255.

    Args:
      source: see the module doc (`model_image_fusion.pth` of the release, ...); None for fresh weights.
      compute_dtype: 'float32' or 'bfloat16' (the HSV blend and the guided filter stay float32).
      fusion_stats, border, release_crop: see `ImageFusionModel`.
    Raises:
      CheckpointMismatchError (a ValueError): the tensors do not fit HSVNet, listed.
    """
    parse_compute_dtype(compute_dtype)  # fail on bad arguments before any work
    _check_stats(fusion_stats)
    if border not in BORDERS:
        raise ValueError(f"border must be one of {BORDERS}, got {border!r}")
    if source is None:
        variables = fresh_variables(image_fusion_shapes(), seed)
    elif not isinstance(source, Mapping) and pathlib.Path(source).is_dir():
        variables = restore_variables(source, image_fusion_shapes())
    else:
        what = f"checkpoint {source}" if not isinstance(source, Mapping) else "state dict"
        variables, _ = state_dict_to_variables(read_state_dict(source), image_fusion_shapes(), what=what)
    variables = jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)), variables)
    return ImageFusionModel(variables, compute_dtype, fusion_stats=fusion_stats, border=border,
                            release_crop=release_crop)
