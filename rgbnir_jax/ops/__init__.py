"""The kernel layer below the networks: operations whose fast formulation depends on the machine
(`ops.kernels`: the `Kernels` a network receives, and `kernel_set`, where "auto" becomes concrete)."""

from rgbnir_jax.ops.kernels import KERNEL_SETS, XLA, Kernels, kernel_set, require_resolved
from rgbnir_jax.ops.machine import backend, compute_dtype, cpu_features

__all__ = ["KERNEL_SETS", "XLA", "Kernels", "kernel_set", "require_resolved", "backend", "compute_dtype",
           "cpu_features"]
