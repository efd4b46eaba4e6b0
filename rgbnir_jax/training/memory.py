"""Keep the train step's peak resident set small: compiler options, and a clean heap before the first step.

XLA's compilation of the train step frees much C-heap memory that glibc keeps in its arenas, in the resident
set, under the step's own buffers.  `compile_step` compiles ahead of the first step and then returns those
pages (`malloc_trim(0)`; a no-op without glibc) and drops JAX's tracing caches, so the compiler's leftovers
and the step's buffers never add up.

`TRAIN_STEP_CPU_OPTIONS`, XLA CPU options for the train step alone:

  xla_cpu_use_fusion_emitters=False   XLA's classic elemental emitters instead of its newer MLIR fusion
                                      emitters: compilation's peak memory about halves, the step as fast.
  xla_cpu_scheduler_type=1            the memory-optimised instruction order (CPU_SCHEDULER_TYPE_MEMORY_
                                      OPTIMIZED): fewer temporaries, as fast.

The inference programs keep XLA's defaults: these options slow them down.  Measurements: docs/performance.md,
"Training memory options".
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys
from typing import Any, Callable

import jax

from rgbnir_jax.compile_progress import announce_compile

__all__ = ["TRAIN_STEP_CPU_OPTIONS", "compile_step", "release_free_heap", "train_step_compiler_options"]

TRAIN_STEP_CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": False, "xla_cpu_scheduler_type": 1}


@functools.lru_cache(maxsize=1)
def _malloc_trim():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):  # musl and others have no malloc_trim
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


def release_free_heap() -> bool:
    """Return the C heap's free pages to the OS (glibc `malloc_trim(0)`); True if that was possible."""
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True


def train_step_compiler_options() -> dict[str, Any] | None:
    """`TRAIN_STEP_CPU_OPTIONS` where JAX's default backend is the CPU, else None (the accelerators' defaults)."""
    return dict(TRAIN_STEP_CPU_OPTIONS) if jax.default_backend() == "cpu" else None


def compile_step(step_fn: Callable, *args: Any) -> Callable:
    """`step_fn` (jitted) compiled for these arguments' shapes and shardings, with the compiler's freed heap
    returned to the OS and JAX's tracing caches dropped before anything runs.  The returned executable takes
    arguments of exactly these shapes (the trainer's batches all have them: fixed crop, whole batches)."""
    with announce_compile("the train step"):  # the first step's wait, said (or loaded from the cache)
        compiled = step_fn.lower(*args).compile()
    jax.clear_caches()
    release_free_heap()
    return compiled
