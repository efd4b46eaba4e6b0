"""Reading checkpoints (PyTorch `.pth`, `.npz`, `.safetensors`, orbax) and mapping them onto flax variables."""

from rgbnir_jax.checkpoint.convert import CheckpointMismatchError, LoadReport, state_dict_to_variables
from rgbnir_jax.checkpoint.sources import read_state_dict, restore_variables, save_variables

__all__ = ["CheckpointMismatchError", "LoadReport", "read_state_dict", "restore_variables", "save_variables",
           "state_dict_to_variables"]
