"""3x3 stride-1 convolutions at RAFT-Stereo's GRU shapes: XLA's conv, shifted dots, Winograd F(2,3) / F(4,3).

Shapes are those of the refinement loop at 544 x 736 (1/4 resolution 136 x 184, 1/8 68 x 92).  Per dtype:
`native` is `lax.conv_general_dilated`, `shifted` the 9 per-tap matrix products (`conv_nhwc`'s bfloat16 path),
`winograd2` / `winograd4` are `winograd_conv3x3(tile=2 / 4)`, `...band4` the same in a loop over
bands of 4 tile rows (`band=4`).  GFLOP/s count the direct convolution's FLOPs
(2 * H * W * 9 * Cin * Cout) for every candidate, so they compare as speed.  `quick=True` uses 1/4 sizes.
The machine's other load moves all numbers: compare rows of one run.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import Case

# The kernel formulations themselves (internal names: this module times them against each other).
from rgbnir_jax.ops.cpu_conv import _shifted_products
from rgbnir_jax.ops.winograd import winograd_conv3x3

# (N, H, W, Cin) -> Cout
SHAPES = (
    ((1, 136, 184, 384), 128),
    ((1, 136, 184, 128), 256),
    ((1, 68, 92, 384), 128),
    ((1, 136, 184, 64), 64),
)


def _fn(method: str):
    def native(x, k, b):
        y = jax.lax.conv_general_dilated(x, k.astype(x.dtype), (1, 1), ((1, 1), (1, 1)),
                                         dimension_numbers=("NHWC", "HWIO", "NHWC"))
        return y + b.astype(x.dtype)

    def shifted(x, k, b):
        return _shifted_products(x, k.astype(x.dtype), 1) + b.astype(x.dtype)

    fns = {
        "native": native,
        "shifted": shifted,
        "winograd2": lambda x, k, b: winograd_conv3x3(x, k, b, tile=2),
        "winograd2band4": lambda x, k, b: winograd_conv3x3(x, k, b, tile=2, band=4),
        "winograd4": lambda x, k, b: winograd_conv3x3(x, k, b, tile=4),
        "winograd4band4": lambda x, k, b: winograd_conv3x3(x, k, b, tile=4, band=4),
    }
    return jax.jit(fns[method])


def conv_setup(shape, cout: int, dtype: str, method: str, seed: int = 0):
    """`setup()` for one case: (jitted fn, (x, kernel, bias)) with x ~ N(0, 1), kernel ~ N(0, 1/(9 Cin))."""
    def setup():
        rng = np.random.default_rng(seed)
        cin = shape[-1]
        x = jnp.asarray(rng.standard_normal(shape, np.float32)).astype(dtype)
        k = jnp.asarray(rng.standard_normal((3, 3, cin, cout), np.float32) / np.sqrt(9 * cin))
        b = jnp.asarray(rng.standard_normal(cout, np.float32) * 0.1)
        return _fn(method), (x, k, b)

    return setup


def direct_flops(shape, cout: int) -> float:
    n, h, w, cin = shape
    return 2.0 * n * h * w * 9 * cin * cout


def benchmarks(*, quick: bool) -> list[Case]:
    """native / shifted / winograd2 / winograd4 per GRU shape, float32 and bfloat16."""
    cases = []
    for shape, cout in SHAPES:
        if quick:
            shape = (shape[0], shape[1] // 4, shape[2] // 4, shape[3])
        label = "x".join(map(str, shape)) + f"-{cout}"
        for dtype, methods in (("float32", ("native", "winograd2", "winograd2band4", "winograd4", "winograd4band4")),
                               ("bfloat16", ("native", "shifted", "winograd2", "winograd2band4"))):
            for method in methods:
                cases.append(Case(f"conv3x3_{method}_{dtype}_{label}", conv_setup(shape, cout, dtype, method),
                                  repeats=3 if quick else 7,
                                  flops=lambda shape=shape, cout=cout: direct_flops(shape, cout),
                                  note="GFLOP/s of the direct conv's FLOPs"))
    return cases
