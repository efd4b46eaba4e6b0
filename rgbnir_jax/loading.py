"""`load_stereo_model`: a RAFT-Stereo `StereoModel` from any kind of checkpoint source."""

from __future__ import annotations

import os
import pathlib
from typing import Any, Mapping

import jax
import jax.numpy as jnp

from rgbnir_jax.checkpoint.convert import state_dict_to_variables, strip_module_prefix
from rgbnir_jax.checkpoint.sources import read_state_dict, restore_variables
from rgbnir_jax.config import RAFTStereoConfig
from rgbnir_jax.inference import StereoModel, init_variables, variable_shapes


def unused_reference_prefixes(config: RAFTStereoConfig) -> tuple[str, ...]:
    """Modules the reference builds (and saves) whatever `n_gru_layers` is, but never runs with fewer levels."""
    prefixes = []
    if config.n_gru_layers < 3:
        prefixes += ["cnet.layer5.", "cnet.outputs32.", "update_block.gru32."]
    if config.n_gru_layers < 2:
        prefixes += ["cnet.layer4.", "cnet.outputs16.", "update_block.gru16."]
    return tuple(prefixes)


def guess_config(state_dict: Mapping[str, Any]) -> RAFTStereoConfig:
    """The released configuration a state dict was saved from: realtime if it has a shared backbone."""
    keys = strip_module_prefix(state_dict)
    if "conv2.0.conv1.weight" in keys and "fnet.conv1.weight" not in keys:
        return RAFTStereoConfig.realtime()
    return RAFTStereoConfig()


def load_stereo_model(source: str | os.PathLike | Mapping[str, Any] | None = None,
                      config: RAFTStereoConfig | None = None, compute_dtype: Any = "float32", *,
                      seed: int = 0) -> StereoModel:
    """A RAFT-Stereo model ready for `disparity(left, right)`.

    Args:
      source: a `.pth` file of the reference (needs the `torch` extra), an `.npz` or `.safetensors` file,
        an orbax checkpoint directory (as written by `StereoModel.save`), a mapping name -> array under the
        released key names (with or without `module.`), or None for fresh weights drawn from `seed`.
      config: the architecture; by default the released standard one, or the realtime one when the
        checkpoint has the realtime model's shared backbone.
      compute_dtype: 'float32' or 'bfloat16'.
    Raises:
      CheckpointMismatchError (a ValueError): the checkpoint's tensors do not fit `config`, with the
        missing, unexpected and mis-shaped keys listed.
    """
    if source is None:
        config = config or RAFTStereoConfig()
        return StereoModel(config, init_variables(config, seed), compute_dtype)
    if not isinstance(source, Mapping) and pathlib.Path(source).is_dir():
        config = config or RAFTStereoConfig()
        variables = restore_variables(source, variable_shapes(config))
        return StereoModel(config, variables, compute_dtype)
    state = read_state_dict(source)
    config = config or guess_config(state)
    what = f"checkpoint {source}" if not isinstance(source, Mapping) else "state dict"
    variables, _ = state_dict_to_variables(state, variable_shapes(config),
                                           ignore_prefixes=unused_reference_prefixes(config), what=what)
    return StereoModel(config, jax.tree_util.tree_map(jnp.asarray, variables), compute_dtype)
