"""Training benchmarks: jitted train steps built the way `training/loop.py` builds them.

Cases: the feature-fusion step of `configs/feature_fusion.py` (frozen `fnet/` and `update_block/`, the loss
the release's step takes: the dense sequence loss alone) at 160 x 352 / 4 iterations and 320 x 720 / 12, as
`train_step` rows in float32 and in bfloat16 (the recipe's dtype) and a float32 `forward` row (the loss alone);
the RAFT-Stereo fine-tuning step (`configs/raft_stereo.py`) and the image-fusion step (`configs/image_fusion.py`)
at 160 x 352 / 4 in both dtypes.  Batch 1, fresh weights, a synthetic batch; `quick=True`: 64 x 96 and 2
iterations.  With `RGBNIR_RELEASE_SRC` (a clone of the authors' release) and `RGBNIR_RAFT_STEREO_SRC` (of
princeton-vl/RAFT-Stereo) each `train_step` row times the reference's step (`benchmarks/release.py`) beside
ours, call for call, on the same batch, iterations, threads and precision, and `vs ref` is our median over
its.  Like the feature-fusion case, the image-fusion case takes the release's step: its HSVNet (batch-norm
encoder) and loss (150 x its photometric rule plus the sequence loss over every prediction).

The state is donated, so the timed callable threads it from call to call (`_Stepper`); compilation goes
through `lower(...).compile()` as `run_case` expects, the way the trainer compiles (`training/memory.compile_step`).
XLA's cost analysis counts the refinement loop's body once, so GFLOP/s is a lower bound.  The profiles of
these steps (where the time and the memory go) and what was tried: docs/performance.md.
"""

from __future__ import annotations

import pathlib
import types

import jax

from benchmarks.common import Case, Reference
from benchmarks.inputs import training_batch as _batch
from benchmarks.sources import RAFT_STEREO_ENV, RELEASE_ENV, raft_stereo_source, release_source
from rgbnir_jax.training import sharding
from rgbnir_jax.training.config import procedural_source, validate
from rgbnir_jax.training.config_file import load_config
from rgbnir_jax.training.loop import build_training
from rgbnir_jax.training.memory import compile_step

CONFIG_DIR = pathlib.Path(__file__).resolve().parents[1] / "configs"

REFERENCE_SOURCES = (RELEASE_ENV, RAFT_STEREO_ENV)  # the references' code (`python -m benchmarks` says how to get it)


def _config(h: int, w: int, iters: int | None, name: str = "feature_fusion", dtype: str = "float32"):
    """configs/<name>.py at batch 1 on an (h, w) crop, on procedural data (no dataset folders needed), fresh
    weights (timing does not depend on their values), in `dtype`.  The feature-fusion step takes the loss the
    release's step takes (the sequence loss alone; the recipe adds its LiDAR and photometric terms), the
    image-fusion step the release's HSVNet and loss (configs/image_fusion.py's `release_loss`)."""
    cfg = load_config(CONFIG_DIR / f"{name}.py")
    cfg.compute_dtype = dtype
    if name == "feature_fusion":
        cfg.loss.lidar_weight = 0.0
        cfg.loss.photometric_weight = 0.0
    if name == "image_fusion":  # fresh variables (no checkpoint to start the encoder from), the release's class
        cfg.image_fusion.start, cfg.image_fusion.encoder_norm = "checkpoint", "batch"
        cfg.image_fusion.photometric, cfg.image_fusion.image_weight = "release", 150.0
        if "disparity_predictions" in cfg.image_fusion:  # configs without the field score every prediction
            cfg.image_fusion.disparity_predictions = "sequence"
    cfg.allow_random_init = True
    cfg.batch_size = 1
    cfg.data.crop = (h, w)
    cfg.data.train = procedural_source(height=h, width=w)
    cfg.data.mixed = []
    if iters is not None:
        cfg.train_iters = iters
    validate(cfg)  # the trainer's own checks (the crop included)
    return cfg


class _Stepper:
    """`step_fn(state, batch)` (state donated) seen as `fn(batch)`, threading the state from call to call;
    `lower(batch).compile()` (what `run_case` times) compiles it as the trainer does (`compile_step`)."""

    def __init__(self, step_fn, state):
        self.step_fn, self.state = step_fn, state

    def lower(self, batch):
        return types.SimpleNamespace(compile=lambda: _Stepper(compile_step(self.step_fn, self.state, batch),
                                                              self.state))

    def cost_analysis(self):
        return self.step_fn.cost_analysis()

    def __call__(self, batch):
        self.state, metrics = self.step_fn(self.state, batch)
        return self.state, metrics


def _setup(h: int, w: int, iters: int | None, name: str = "feature_fusion", *, dtype: str = "float32",
           forward_only: bool = False):
    def setup():
        setup = build_training(_config(h, w, iters, name, dtype))  # exactly as train.py builds it
        step_fn, state, split = setup.step_fn, setup.state, setup.batch_sharding
        batch = sharding.global_batch(_batch(h, w), split)
        if forward_only:  # the loss alone (no gradient), same task, parameters and batch
            key = jax.random.PRNGKey(0)
            loss = jax.jit(lambda params, batch: setup.task.loss_fn(params, state.model_state, batch, key)[0])
            return loss, (state.params, batch)
        return _Stepper(step_fn, state), (batch,)

    return setup


def benchmarks(*, quick: bool) -> list[Case]:
    sizes = [(64, 96, 2)] if quick else [(160, 352, 4), (320, 720, 12)]
    release, stereo = release_source(), raft_stereo_source()
    sources = {"feature_fusion": release and {"src": str(release)},  # the reference steps' clones, if named
               "raft_stereo": stereo and {"src": str(stereo)},
               "image_fusion": release and stereo and {"src": str(release), "stereo_src": str(stereo)}}
    notes = {"feature_fusion": "the authors' release's step", "raft_stereo": "princeton-vl train_stereo step",
             "image_fusion": "the release's HSVNet step"}

    def reference(name, h, w, iters, dtype):
        if not sources[name]:
            return None
        return Reference(f"{name}_step", dict(sources[name], h=h, w=w, iters=iters, dtype=dtype), notes[name])

    cases = []
    note = "jit(train_step), state donated and threaded; fresh weights, synthetic batch"
    repeats = 1 if quick else 3
    for h, w, iters in sizes:
        tag = f"b1_{h}x{w}_{iters}it"
        for dtype in ("float32", "bfloat16"):
            cases.append(Case(f"train_step_feature_fusion_{dtype}_{tag}", _setup(h, w, iters, dtype=dtype),
                              repeats=repeats, units="samples", note=note,
                              reference=reference("feature_fusion", h, w, iters, dtype)))
        cases.append(Case(f"forward_feature_fusion_float32_{tag}", _setup(h, w, iters, forward_only=True),
                          repeats=repeats, units="samples", note="loss only, no gradient"))
    h, w, iters = sizes[0]
    for name in ("raft_stereo", "image_fusion"):
        for dtype in ("float32", "bfloat16"):
            cases.append(Case(f"train_step_{name}_{dtype}_b1_{h}x{w}_{iters}it", _setup(h, w, iters, name, dtype=dtype),
                              repeats=repeats, units="samples", note=note,
                              reference=reference(name, h, w, iters, dtype)))
    return cases
