"""The kernel sets the networks receive: one small interface and its precision, chosen where a model is set up.

A `Kernels` is what a network calls for the few operations whose fast formulation depends on the backend,
and the precision the network computes in (`dtype`, float32 or bfloat16):

    conv(x, kernel, stride, padding)          (N, H, W, Cin) x HWIO -> (N, ho, wo, Cout), in x's dtype
    add_bias(y, bias)                          y + bias over the last axis, in y's dtype
    instance_norm(x, eps)                      per-sample, per-channel normalisation over H, W
    gru_gates(zr, cz, cr, h, keep_dtype)       ConvGRU gates: (z, r * h), float32
    gru_blend(q_pre, cq, h, z, keep_dtype)     ConvGRU state: (1 - z) h + z tanh(q_pre + cq), float32

Sets (`kernel_set(name, dtype)`):
  "xla"  plain lax operations and JAX's autodiff (`ops.xla`): the reference, and what every accelerator gets.
  "cpu"  the CPU backend's formulations (`ops.cpu_conv`, `ops.cpu_norms`, `ops.cpu_gru`): gradients
         written by hand that stay on XLA's fast CPU kernels inside the refinement loop's scan, residuals
         stored compactly; bfloat16 convolutions as matrix products only where the CPU multiplies bfloat16
         matrices fast (AMX or Zen 5, `ops.machine.bf16_products_pay`).
  "auto" "cpu" when the computation runs on the CPU backend, else "xla".

Every set computes the same values and gradients up to floating-point rounding.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax.numpy as jnp
import numpy as np

from rgbnir_jax.ops import cpu_conv, cpu_gru, cpu_norms, xla
from rgbnir_jax.ops.machine import backend, bf16_products_pay, compute_dtype, cpu_features

KERNEL_SETS = ("auto", "xla", "cpu")
DTYPES = ("float32", "bfloat16")  # a `Kernels`' precisions; "auto" is resolved before one is made


def dtype_name(dtype: Any) -> str:
    """'float32' or 'bfloat16' for a name or a numpy / jnp dtype; ValueError for anything else, "auto" too."""
    try:
        name = dtype if isinstance(dtype, str) else np.dtype(dtype).name
    except TypeError:
        name = None
    if name not in DTYPES:
        raise ValueError(f"dtype must be one of {', '.join(DTYPES)} (a resolved precision: 'auto' is resolved "
                         f"once, by rgbnir_jax.ops.kernel_set where the model or run is set up), got {dtype!r}")
    return name


@dataclasses.dataclass(frozen=True, kw_only=True)
class Kernels:
    """One kernel set in one precision (hashable: a flax module field).  `name` says which set ("xla" or
    "cpu"), `formulation` how it was chosen, `dtype` (a jnp dtype, float32 or bfloat16) the precision the
    network's convolutions and activations compute in.  Made by `kernel_set`; `with_dtype` gives the same
    set in another precision (e.g. a float32 stem in a bfloat16 encoder)."""

    name: str
    formulation: str
    conv: Callable
    add_bias: Callable
    instance_norm: Callable
    gru_gates: Callable
    gru_blend: Callable
    bf16_products: bool = False
    dtype: Any = jnp.float32

    def __post_init__(self):
        if self.name not in KERNEL_SETS[1:]:
            raise ValueError(f"Kernels.name must be one of {', '.join(KERNEL_SETS[1:])}, got {self.name!r}")
        object.__setattr__(self, "dtype", jnp.dtype(dtype_name(self.dtype)))

    def with_dtype(self, dtype: Any) -> "Kernels":
        """This set computing in `dtype` ('float32' / 'bfloat16' or the jnp dtype; not 'auto')."""
        return _rebuild(self.name, self.bf16_products, dtype_name(dtype))

    def __repr__(self) -> str:
        return f"Kernels({self.name}, {self.dtype.name}: {self.formulation})"

    def __reduce__(self):  # copies and pickles are the same set (custom_vjp functions do not pickle)
        return _rebuild, (self.name, self.bf16_products, self.dtype.name)

    def __deepcopy__(self, memo):
        return self


@functools.lru_cache(maxsize=None)
def _xla(dtype: str) -> Kernels:
    return Kernels(name="xla", formulation="lax operations, JAX's autodiff", conv=xla.conv, add_bias=xla.add_bias,
                   instance_norm=xla.instance_norm, gru_gates=xla.gru_gates, gru_blend=xla.gru_blend, dtype=dtype)


XLA = _xla("float32")


@functools.lru_cache(maxsize=None)
def _cpu(bf16_products: bool, dtype: str) -> Kernels:
    conv = functools.partial(_cpu_conv, bf16_products=bf16_products)
    formulation = ("hand-written gradients; bfloat16 convolutions as matrix products" if bf16_products
                   else "hand-written gradients; XLA's own convolutions")
    return Kernels(name="cpu", formulation=formulation, conv=conv, add_bias=cpu_norms.add_bias,
                   instance_norm=cpu_norms.instance_norm, gru_gates=cpu_gru.gru_gates, gru_blend=cpu_gru.gru_blend,
                   bf16_products=bf16_products, dtype=dtype)


def _cpu_conv(x, kernel, stride, padding, *, bf16_products):
    return cpu_conv.conv2d(x, kernel, stride, padding, bf16_products)


def _rebuild(name: str, bf16_products: bool, dtype: str = "float32") -> Kernels:
    return _xla(dtype) if name == "xla" else _cpu(bool(bf16_products), dtype)


def kernel_set(name: "str | Kernels" = "auto", dtype: Any = "float32", *,
               bf16_products: bool | None = None) -> Kernels:
    """The `Kernels` called `name` ("auto", "xla" or "cpu"; a `Kernels` comes back in `dtype`) computing in
    `dtype` ("auto", "float32", "bfloat16" or a jnp dtype); equal arguments give the same object.

    The one place "auto" becomes concrete, called once where a model or run is set up: kernels "auto" is
    "cpu" on the CPU backend, else "xla"; dtype "auto" is bfloat16 where it is faster
    (`ops.machine.compute_dtype`).  `bf16_products` (the "cpu" set's matrix-product convolutions) defaults
    to `ops.machine.bf16_products_pay` on this CPU."""
    dtype = compute_dtype(dtype) if isinstance(dtype, str) and dtype == "auto" else dtype_name(dtype)
    if isinstance(name, Kernels):
        return name.with_dtype(dtype)
    if name not in KERNEL_SETS:
        raise ValueError(f"kernels must be one of {', '.join(KERNEL_SETS)}, got {name!r}")
    if name == "auto":
        name = "cpu" if backend() == "cpu" else "xla"
    if name == "xla":
        return _xla(dtype)
    return _cpu(bf16_products_pay(cpu_features()) if bf16_products is None else bool(bf16_products), dtype)


def require_resolved(kernels: Any, owner: str) -> Kernels:
    """`kernels` if it is a `Kernels`; else the ValueError of a programming error: a kernel set's name
    (e.g. "auto") handed to `owner`, below the setup that resolves it."""
    if not isinstance(kernels, Kernels):
        raise ValueError(f"{owner}: kernels must be a resolved rgbnir_jax.ops.Kernels (made once by "
                         f"rgbnir_jax.ops.kernel_set where the model or run is set up), got {kernels!r}")
    return kernels
