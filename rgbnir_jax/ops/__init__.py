"""The kernel layer below the networks: operations whose fast formulation depends on the machine.

`kernel_set("auto" | "xla" | "cpu")` returns the `Kernels` a network receives as its `kernels` field;
`machine.compute_dtype("auto")` the precision that is faster here.  See `ops.kernels`.
"""

from rgbnir_jax.ops.kernels import KERNEL_SETS, XLA, Kernels, kernel_set
from rgbnir_jax.ops.machine import backend, compute_dtype, cpu_features

__all__ = ["KERNEL_SETS", "XLA", "Kernels", "kernel_set", "backend", "compute_dtype", "cpu_features"]
