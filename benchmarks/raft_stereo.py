"""RAFT-Stereo benchmarks: standard (32 iterations) and realtime (7) at 544 x 736, float32 and bfloat16.

The reference time (`STANDARD_REFERENCE_S`) is the official PyTorch code's on this project's 2-core machine kind
for the standard configuration (docs/performance.md).  Weights are freshly initialised
(timing does not depend on their values).  `quick=True` uses a tiny size to check that the cases run.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rgbnir_jax import RAFTStereoConfig, load_stereo_model, make_disparity_fn
from benchmarks.common import Case, compiled_flops
from rgbnir_jax.models.raft_stereo import RAFTStereo

STANDARD_REFERENCE_S = 22.5


def _setup(config, h: int, w: int, iters: int, dtype: str):
    def setup():
        rng = np.random.default_rng(0)
        left = rng.integers(0, 256, (1, h, w, 3)).astype(np.float32)
        right = np.roll(left, -8, axis=2)
        fn = make_disparity_fn(config, iters, compute_dtype=dtype)
        return fn, (load_stereo_model(None, config).variables, jnp.asarray(left), jnp.asarray(right))

    return setup


def _flops(config, h: int, w: int, iters: int):
    """Encoders + `iters` refinement steps: the scan body's FLOPs times the iteration count."""
    def count():
        variables = load_stereo_model(None, config).variables
        x = jnp.zeros((1, h, w, 3), jnp.float32)
        model = RAFTStereo(config)
        encode = jax.jit(lambda v, a, b: model.apply(v, a, b, method=RAFTStereo.encode))
        one = compiled_flops(make_disparity_fn(config, 1, kernels="xla"), variables, x, x)
        body = one - compiled_flops(encode, variables, x, x)
        return one + (iters - 1) * body

    return count


def benchmarks(*, quick: bool) -> list[Case]:
    h, w = (64, 96) if quick else (544, 736)
    cases = []
    for label, config, iters in (("standard", RAFTStereoConfig(), 32), ("realtime", RAFTStereoConfig.realtime(), 7)):
        iters = 2 if quick else iters
        for dtype in ("float32", "bfloat16"):
            reference = STANDARD_REFERENCE_S if (label == "standard" and not quick) else None
            cases.append(Case(f"raft_stereo_{label}_{dtype}_{h}x{w}_{iters}it", _setup(config, h, w, iters, dtype),
                              repeats=1 if quick else 3, units="frames", reference_s=reference,
                              note="reference = official PyTorch RAFT-Stereo" if reference else "",
                              flops=_flops(config, h, w, iters)))
    return cases
