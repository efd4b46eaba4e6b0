"""Reading checkpoints (PyTorch `.pth`, `.npz`, `.safetensors`, orbax) and mapping them onto flax variables."""

from rgbnir_jax.checkpoint.convert import (CheckpointMismatchError, LoadReport, describe_checkpoint, path_names,
                                           state_dict_to_variables, strip_module_prefix, to_flax_array, torch_key,
                                           variables_to_state_dict)
from rgbnir_jax.checkpoint.detect import checkpoint_kind
from rgbnir_jax.checkpoint.digest import CheckpointCorruptError, tensor_digest
from rgbnir_jax.checkpoint.saving import save_variables
from rgbnir_jax.checkpoint.sources import UnreadableCheckpointError, read_metadata, read_state_dict

__all__ = ["CheckpointCorruptError", "CheckpointMismatchError", "LoadReport", "UnreadableCheckpointError",
           "checkpoint_kind", "describe_checkpoint", "path_names", "read_metadata",
           "read_state_dict", "save_variables", "tensor_digest", "state_dict_to_variables", "strip_module_prefix",
           "to_flax_array", "torch_key", "variables_to_state_dict"]
