"""What the computation runs on: the JAX backend, the CPU's matrix features, and the dtype that is faster there.

`compute_dtype("auto")` is bfloat16 where bfloat16 is the faster precision (an accelerator, or a CPU with AMX,
whose bfloat16 matrix products run several times faster than float32 ones) and float32 elsewhere (a CPU
without AMX converts bfloat16 to float32 around its kernels and gains nothing).
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import jax


def backend() -> str:
    """The default JAX backend's platform: "cpu", "gpu" or "tpu"."""
    return jax.default_backend()


@dataclasses.dataclass(frozen=True)
class CPUFeatures:
    """The x86 features that decide the CPU kernels' formulations (Linux's /proc/cpuinfo flags)."""

    amx: bool = False          # amx_bf16: bfloat16 tile matrix products
    avx512_bf16: bool = False  # bfloat16 dot products in AVX-512 registers
    name: str = "unknown CPU"


@functools.lru_cache(maxsize=1)
def cpu_features(cpuinfo: str = "/proc/cpuinfo") -> CPUFeatures:
    """The features of this machine's CPU; none where /proc/cpuinfo is not readable (e.g. macOS)."""
    try:
        text = pathlib.Path(cpuinfo).read_text(errors="replace")
    except OSError:
        return CPUFeatures()
    flags, name = set(), "unknown CPU"
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags" and not flags:
            flags = set(value.split())
        elif key.strip() == "model name" and name == "unknown CPU":
            name = value.strip()
    return CPUFeatures(amx="amx_bf16" in flags, avx512_bf16="avx512_bf16" in flags, name=name)


def bfloat16_is_faster() -> bool:
    """Whether bfloat16 computes faster than float32 here: an accelerator, or a CPU with AMX."""
    return backend() != "cpu" or cpu_features().amx


def compute_dtype(name: str) -> str:
    """`name` ("auto", "float32", "bfloat16") resolved: "auto" -> bfloat16 where it is faster, else float32."""
    if name == "auto":
        return "bfloat16" if bfloat16_is_faster() else "float32"
    return name
