"""`python -m benchmarks.precision [--rounds N] [--large] [--quick]`: the fastest precision and kernel formulations
on this machine, against what `compute_dtype="auto"` and `kernels="auto"` pick here.

Times, interleaved (every candidate once per round, `--rounds` rounds, medians; compilation first and apart):
RAFT-Stereo inference (the released standard architecture, 256 x 352, 12 iterations, batch 1) and the
feature-fusion train step (configs/feature_fusion.py, 160 x 352 crop, 4 iterations, batch 1), each in float32
and in bfloat16, with the `xla` kernels and the `cpu` kernels with and without the bfloat16 matrix-product
convolutions (the formulation the `cpu` set takes where `ops.machine.bf16_products_pay`).  `--large`: the kernel
study's larger sizes (RAFT-Stereo 544 x 736 / 32 iterations, the step at 320 x 720 / 6), three candidates each (float32
`cpu`, bfloat16 `xla`, bfloat16 `cpu` with the matrix products).  Prints one table and auto's picks; the
results go to docs/performance.md ("Precision and formulations per CPU").
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from unittest import mock

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.training import _Stepper, _batch, _config
from rgbnir_jax import RAFTStereoConfig, load_stereo_model, make_disparity_fn
from rgbnir_jax.ops import kernels as kernel_sets
from rgbnir_jax.ops.machine import compute_dtype, cpu_features
from rgbnir_jax.training import sharding
from rgbnir_jax.training.loop import build_training
from rgbnir_jax.training.memory import compile_step

# (label, compute dtype, kernel set, bfloat16 matrix-product convolutions)
VARIANTS = (("float32, cpu", "float32", "cpu", False), ("float32, xla", "float32", "xla", False),
            ("bfloat16, xla", "bfloat16", "xla", False), ("bfloat16, cpu", "bfloat16", "cpu", False),
            ("bfloat16, cpu + bf16 products", "bfloat16", "cpu", True))
STEP_VARIANTS = ("float32, cpu", "bfloat16, cpu", "bfloat16, cpu + bf16 products")
LARGE_VARIANTS = ("float32, cpu", "bfloat16, xla", "bfloat16, cpu + bf16 products")


@contextlib.contextmanager
def _products(on: bool):
    """The `cpu` kernel set built with (`on`) or without the bfloat16 matrix products, whatever this CPU has."""
    with mock.patch.object(kernel_sets, "bf16_products_pay", lambda features: on):
        yield


def _inference(h, w, iters, dtype, kernels, products):
    config = RAFTStereoConfig()
    rng = np.random.default_rng(0)
    left = jnp.asarray(rng.integers(0, 256, (1, h, w, 3)).astype(np.float32))
    right = jnp.roll(left, -8, axis=2)
    variables = load_stereo_model(None, config).variables
    with _products(products):
        fn = make_disparity_fn(config, iters, compute_dtype=dtype, kernels=kernels)
        start = time.perf_counter()
        compiled = fn.lower(variables, left, right).compile()
    compile_s = time.perf_counter() - start
    return (lambda: jax.block_until_ready(compiled(variables, left, right))), compile_s


def _train_step(h, w, iters, dtype, kernels, products):
    cfg = _config(h, w, iters, "feature_fusion", dtype)
    cfg.kernels = kernels
    with _products(products):
        setup = build_training(cfg)
        stepper = _Stepper(setup.step_fn, setup.state)
        batch = sharding.global_batch(_batch(h, w), setup.batch_sharding)
        start = time.perf_counter()
        compiled = compile_step(setup.step_fn, stepper.state, batch)
    compile_s = time.perf_counter() - start

    def step():
        stepper.state, metrics = compiled(stepper.state, batch)
        jax.block_until_ready(metrics)

    return step, compile_s


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.precision", description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds (default %(default)s)")
    p.add_argument("--large", action="store_true", help="the kernel-layer study's larger sizes, three candidates each")
    p.add_argument("--quick", action="store_true", help="tiny sizes: check that every case runs")
    args = p.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)
    inf_size, step_size = ((64, 96, 2), (64, 96, 2)) if args.quick else ((256, 352, 12), (160, 352, 4))
    inference_variants, step_variants = [v[0] for v in VARIANTS], STEP_VARIANTS
    if args.large:
        inf_size, step_size = (544, 736, 32), (320, 720, 6)
        inference_variants = step_variants = LARGE_VARIANTS
    features = cpu_features()
    print(f"# {features.name}: AMX {features.amx}, AVX-512 BF16 {features.avx512_bf16}; jax {jax.__version__} "
          f"on {jax.devices()[0].platform}")
    cases = {}
    for label, dtype, kernels, products in (v for v in VARIANTS if v[0] in inference_variants):
        cases[f"RAFT-Stereo {'x'.join(map(str, inf_size[:2]))} / {inf_size[2]} it, {label}"] = \
            _inference(*inf_size, dtype, kernels, products)
    for label, dtype, kernels, products in VARIANTS:
        if label in step_variants:
            cases[f"feature-fusion step {'x'.join(map(str, step_size[:2]))} / {step_size[2]} it, {label}"] = \
                _train_step(*step_size, dtype, kernels, products)
    times = {name: [] for name in cases}
    for name, (run, _) in cases.items():
        run()  # warm-up
    for _ in range(args.rounds):
        for name, (run, _) in cases.items():
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
    print(f"| case | compile s | median s ({args.rounds} interleaved) | min s |\n|---|---:|---:|---:|")
    for name, (_, compile_s) in cases.items():
        print(f"| {name} | {compile_s:.1f} | {statistics.median(times[name]):.3f} | {min(times[name]):.3f} |")
    picked = kernel_sets.kernel_set("auto")
    print(f"auto here: compute_dtype {compute_dtype('auto')}, kernels {picked.name} ({picked.formulation})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
