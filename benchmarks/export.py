"""Benchmarks of the exported stereo programs: jitted JAX, the `jax.export` artifact and ONNX on onnxruntime.

`python -m benchmarks --areas export`.  Each model is timed three ways on the same inputs: the jitted
JAX program (`make_disparity_fn` / `make_feature_fusion_fn`, compile timed apart), the deserialized `jax.export` artifact
(`load_exported`; its first call compiles and is the warm-up) and the ONNX graph on onnxruntime's CPU
provider (`load_onnx`, default threads; needs the `[export]` extra, else the ONNX rows are skipped).  Weights
are fresh (timing does not depend on their values).  The conversions themselves run in `setup`, untimed.

The warm start's measurement on a rendered sequence is `python -m benchmarks.warm_start`.
"""

from __future__ import annotations

import importlib.util
import sys
import tempfile

import jax.numpy as jnp
import numpy as np

from rgbnir_jax import (FeatureFusionConfig, RAFTStereoConfig, StereoModel, export, load_feature_fusion_model,
                        load_stereo_model, make_disparity_fn, make_feature_fusion_fn)
from benchmarks.common import Case

_TMP = tempfile.TemporaryDirectory(prefix="rgbnir-bench-export-")


def _inputs(model, h: int, w: int) -> tuple:
    rng = np.random.default_rng(0)
    return tuple(rng.uniform(0, 255, (1, h, w, c)).astype(np.float32) for _, c in model.images)


def _jit_setup(make, h, w, iters):
    def setup():
        model = make()
        fn = (make_disparity_fn if isinstance(model, StereoModel) else make_feature_fusion_fn)(model.config, iters)
        return fn, (model.variables, *(jnp.asarray(x) for x in _inputs(model, h, w)))
    return setup


def _file_setup(make, h, w, iters, path, write, load):
    """The model written by `write` (`export_stablehlo` or `to_onnx`) into `path` and read back by `load`."""
    def setup():
        model = make()
        write(model, f"{_TMP.name}/{path}", height=h, width=w, iters=iters)
        return load(f"{_TMP.name}/{path}"), _inputs(model, h, w)
    return setup


def benchmarks(*, quick: bool) -> list[Case]:
    """RAFT-Stereo realtime (7 iterations, 480 x 640) and feature fusion (12 iterations, 240 x 320)."""
    small_ff = FeatureFusionConfig(hidden_dims=(32, 32, 32), n_downsample=3, n_gru_layers=1, corr_levels=2)
    models = [
        ("raft_realtime", lambda: load_stereo_model(None, RAFTStereoConfig.realtime()),
         (64, 96, 2) if quick else (480, 640, 7)),
        ("feature_fusion", lambda: load_feature_fusion_model(None, small_ff if quick else FeatureFusionConfig()),
         (64, 96, 2) if quick else (240, 320, 12)),
    ]
    onnx = all(importlib.util.find_spec(m) is not None for m in ("jax2onnx", "onnxruntime"))
    repeats = 1 if quick else 3
    cases = []
    for name, make, (h, w, iters) in models:
        tag = f"{name}_{h}x{w}_{iters}it"
        cases.append(Case(name=f"export_jit_{tag}", setup=_jit_setup(make, h, w, iters), repeats=repeats,
                          units="frames", note="jitted JAX, variables bound"))
        stablehlo = _file_setup(make, h, w, iters, f"{tag}.jaxexport", export.export_stablehlo, export.load_exported)
        cases.append(Case(name=f"export_stablehlo_{tag}", setup=stablehlo, repeats=repeats, units="frames",
                          note="jax.export artifact, deserialized"))
        if onnx:
            setup = _file_setup(make, h, w, iters, f"{tag}.onnx", export.to_onnx, export.load_onnx)
            cases.append(Case(name=f"export_onnxruntime_{tag}", setup=setup, repeats=repeats, units="frames",
                              note="jax2onnx graph on onnxruntime CPU"))
        else:
            print(f"# export_onnxruntime_{tag}: skipped (needs the [export] extra)", file=sys.stderr)
    return cases

