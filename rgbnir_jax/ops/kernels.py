"""The kernel sets the networks receive: one small interface, chosen for the machine at hand.

A `Kernels` is what a network calls for the few operations whose fast formulation depends on the backend:

    conv(x, kernel, stride, padding)          (N, H, W, Cin) x HWIO -> (N, ho, wo, Cout), in x's dtype
    add_bias(y, bias)                          y + bias over the last axis, in y's dtype
    instance_norm(x, eps)                      per-sample, per-channel normalisation over H, W
    gru_gates(zr, cz, cr, h, keep_dtype)       ConvGRU gates: (z, r * h), float32
    gru_blend(q_pre, cq, h, z, keep_dtype)     ConvGRU state: (1 - z) h + z tanh(q_pre + cq), float32

Sets (`kernel_set(name)`):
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
from typing import Callable

from rgbnir_jax.ops import cpu_conv, cpu_gru, cpu_norms, xla
from rgbnir_jax.ops.machine import backend, bf16_products_pay, cpu_features

KERNEL_SETS = ("auto", "xla", "cpu")


@dataclasses.dataclass(frozen=True)
class Kernels:
    """One kernel set (hashable: a flax module field).  `name` says which set, `formulation` how it was chosen."""

    name: str
    formulation: str
    conv: Callable
    add_bias: Callable
    instance_norm: Callable
    gru_gates: Callable
    gru_blend: Callable
    bf16_products: bool = False

    def __repr__(self) -> str:
        return f"Kernels({self.name}: {self.formulation})"

    def __reduce__(self):  # copies and pickles are the same set (custom_vjp functions do not pickle)
        return _rebuild, (self.name, self.bf16_products)

    def __deepcopy__(self, memo):
        return self


XLA = Kernels("xla", "lax operations, JAX's autodiff", xla.conv, xla.add_bias, xla.instance_norm, xla.gru_gates,
              xla.gru_blend)


@functools.lru_cache(maxsize=None)
def _cpu(bf16_products: bool) -> Kernels:
    conv = functools.partial(_cpu_conv, bf16_products=bf16_products)
    formulation = ("hand-written gradients; bfloat16 convolutions as matrix products" if bf16_products
                   else "hand-written gradients; XLA's own convolutions")
    return Kernels("cpu", formulation, conv, cpu_norms.add_bias, cpu_norms.instance_norm, cpu_gru.gru_gates,
                   cpu_gru.gru_blend, bf16_products)


def _cpu_conv(x, kernel, stride, padding, *, bf16_products):
    return cpu_conv.conv2d(x, kernel, stride, padding, bf16_products)


def _rebuild(name: str, bf16_products: bool) -> "Kernels":
    return XLA if name == "xla" else _cpu(bf16_products)


def kernel_set(name: "str | Kernels" = "auto", *, bf16_products: bool | None = None) -> Kernels:
    """The `Kernels` called `name` ("auto", "xla" or "cpu"; a `Kernels` is returned as it is).

    "auto" is "cpu" on the CPU backend (`ops.machine.backend()`), else "xla".  `bf16_products` (the "cpu"
    set's bfloat16 matrix-product convolutions) defaults to whether they pay on this CPU
    (`ops.machine.bf16_products_pay`); the xla set has none.
    """
    if isinstance(name, Kernels):
        return name
    if name not in KERNEL_SETS:
        raise ValueError(f"kernels must be one of {', '.join(KERNEL_SETS)}, got {name!r}")
    if name == "auto":
        name = "cpu" if backend() == "cpu" else "xla"
    if name == "xla":
        return XLA
    return _cpu(bf16_products_pay(cpu_features()) if bf16_products is None else bool(bf16_products))
