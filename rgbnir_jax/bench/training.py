"""Training benchmarks: jitted train steps built the way `training/loop.py` builds them.

Cases.  `configs/feature_fusion.py` gives the main task (bAFF fusion, schedule fusion,nir, hidden 128x3,
n_downsample 2, 3 GRU levels, its losses: dense sequence + LiDAR + photometric), the optimiser with its frozen
parts (`fnet/`, `update_block/`, so only the fusion, `conv_pyramid`, `cnet` and `context_zqr_convs` train)
and the state donated to the step.  Batch 1, fresh weights (no checkpoint), a synthetic batch: random RGB /
NIR pairs, a random dense disparity, all valid, no LiDAR samples; float32, as the release runs on a CPU
(its `torch.cuda.amp.autocast` does nothing there).  Two sizes: 160 x 352 with 4 iterations and 320 x 720
with 12 (24 GRU updates, every one upsampled into the loss; the recipe itself trains with 7), each as a full
`train_step` row and a `forward` row (the loss alone, no gradient).  Also the RAFT-Stereo fine-tuning step
(`configs/raft_stereo.py`) and the image-fusion step (`configs/image_fusion.py`, HSVNet through a frozen
RAFT-Stereo) at 160 x 352, 4 iterations.  `quick=True`: 64 x 96 and 2 iterations.

The state is donated, so the timed callable keeps it: each call feeds the state the previous call returned
(`_Stepper`); compilation goes through `lower(...).compile()` as `run_case` expects, so it is timed apart,
and the compiler's freed heap is handed back afterwards as the trainer does (`training/memory.py`).  XLA's
cost analysis counts the refinement loop's body once, so GFLOP/s is a lower bound.

Where the time goes (issue 11; jax.profiler trace of the 160 x 352 / 4-iteration feature-fusion step, per-HLO-op
times summed over both threads and mapped to model paths through the ops' metadata; 2-core Intel Xeon
(Sapphire Rapids, AVX-512 + AMX), XLA CPU with YNNPACK):

  before (7.5 s a step; the forward alone 1.9 s):
    56 %  the refinement loop's input-gradient convolutions: JAX transposes a convolution into one with the
          kernel relabelled (`dim_labels=b01f_01oi->b01f`); inside the scan XLA runs those on its generic Eigen
          path at 3-8x the cost of the forward convolution (at top level it re-lays the kernel out and uses
          YNNPACK) -- gru08 28 %, flow and mask heads 19 %, gru16 7 %, motion encoder 2 %
    44 %  everything else: the loop's forward, the encoders, the top-level backward (YNNPACK convolutions)
  after (`rgbnir_jax.models.conv_vjp`: the input gradient as a forward convolution with the flipped, transposed
  kernel; the step differentiating only through trainable parameters; 3.3-3.6 s a step on a quiet machine):
    40 %  encoders' forward at the top level, of which the frozen `fnet` at full resolution (batch 4: RGB and
          NIR, left and right) ~25 %: layer1 ~9 %, layer2 ~5 %, conv1 ~3 %
    27 %  loop backward: gru08 input gradients 9.4 %, flow head 3.6 %, mask head 3.5 %, gru16 2.5 %, convex
          upsampling's backward 2.5 %, gradient accumulation of the context (cz, cr, cq) ~1 %
    24 %  loop forward: gru08 8.5 %, flow head 3.3 %, mask head 3.2 %, gru16 2.9 %, motion encoder 1.8 %
     9 %  top-level backward (fusion, conv_pyramid, context network: weight and input gradients) and AdamW
  Convolutions and matrix products (YNNPACK fusions) are 79 % of the op time; no single elementwise fusion
  exceeds 2.5 %.  The correlation lookup's backward is under 1 %.
"""

from __future__ import annotations

import importlib.util
import pathlib

import jax
import numpy as np

from rgbnir_jax.bench.common import Case
from rgbnir_jax.training import sharding
from rgbnir_jax.training.config import procedural_source, validate
from rgbnir_jax.training.loop import build_training
from rgbnir_jax.training.memory import release_free_heap

CONFIG_DIR = pathlib.Path(__file__).resolve().parents[2] / "configs"
CONFIG_PATH = CONFIG_DIR / "feature_fusion.py"


def _base_config(name: str = "feature_fusion"):
    spec = importlib.util.spec_from_file_location(f"_{name}_config", CONFIG_DIR / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.get_config()


def _config(h: int, w: int, iters: int | None, name: str = "feature_fusion"):
    """configs/<name>.py at batch 1 on an (h, w) crop, on procedural data (no dataset folders needed), fresh
    weights (timing does not depend on their values)."""
    cfg = _base_config(name)
    cfg.compute_dtype = "float32"  # as the release runs on a CPU: its autocast is CUDA's, a no-op here
    cfg.allow_random_init = True
    cfg.batch_size = 1
    cfg.data.crop = (h, w)
    cfg.data.train = procedural_source(height=h, width=w)
    cfg.data.mixed = []
    if iters is not None:
        cfg.train_iters = iters
    validate(cfg)  # the trainer's own checks (the crop included)
    return cfg


def _batch(h: int, w: int, seed: int = 0) -> dict[str, np.ndarray]:
    """The host arrays `tasks.feature_fusion_task`'s loss reads (see `rgbnir_jax.training.tasks`), batch 1."""
    rng = np.random.default_rng(seed)
    rgb_left = rng.integers(0, 256, (1, h, w, 3), dtype=np.uint8)
    nir_left = rng.integers(0, 256, (1, h, w, 1), dtype=np.uint8)
    return {
        "rgb_left": rgb_left, "rgb_right": np.roll(rgb_left, -8, axis=2),
        "nir_left": nir_left, "nir_right": np.roll(nir_left, -8, axis=2),
        "disparity": rng.uniform(0.0, 64.0, (1, h, w)).astype(np.float32),
        "valid": np.ones((1, h, w), bool),
        "fx": np.full((1,), 700.0, np.float32), "baseline_m": np.full((1,), 0.1, np.float32),
        "lidar": np.zeros((1,), bool),
    }


class _Compiled:
    """The compiled step as a callable of the batch alone: it threads the (donated) state from call to call."""

    def __init__(self, compiled, owner):
        self._compiled, self._owner = compiled, owner

    def cost_analysis(self):
        return self._compiled.cost_analysis()

    def __call__(self, batch):
        self._owner.state, metrics = self._compiled(self._owner.state, batch)
        return self._owner.state, metrics


class _Lowered:
    def __init__(self, lowered, owner):
        self._lowered, self._owner = lowered, owner

    def compile(self):
        compiled = self._lowered.compile()
        release_free_heap()  # as the trainer does after its first (compiling) step
        return _Compiled(compiled, self._owner)


class _Stepper:
    """`step_fn(state, batch)` (jitted, state donated) seen as `fn(batch)` with `.lower`, for `run_case`."""

    def __init__(self, step_fn, state):
        self.step_fn, self.state = step_fn, state

    def lower(self, batch):
        return _Lowered(self.step_fn.lower(self.state, batch), self)

    def __call__(self, batch):
        self.state, metrics = self.step_fn(self.state, batch)
        return self.state, metrics


def _setup(h: int, w: int, iters: int | None, name: str = "feature_fusion", *, forward_only: bool = False):
    def setup():
        setup = build_training(_config(h, w, iters, name))  # exactly as train.py builds it
        step_fn, state, split = setup.step_fn, setup.state, setup.batch_sharding
        batch = sharding.global_batch(_batch(h, w), split)
        if forward_only:  # the loss alone (no gradient), same task, parameters and batch
            key = jax.random.PRNGKey(0)
            loss = jax.jit(lambda params, batch: setup.task.loss_fn(params, state.model_state, batch, key)[0])
            return loss, (state.params, batch)
        return _Stepper(step_fn, state), (batch,)

    return setup


def benchmarks(*, quick: bool) -> list[Case]:
    sizes = [(64, 96, 2)] if quick else [(160, 352, 4), (320, 720, 12)]  # issue 11's two cases
    cases = []
    note = "jit(train_step), state donated and threaded; fresh weights, synthetic batch"
    for h, w, iters in sizes:
        label = iters
        for kind, forward_only in (("train_step", False), ("forward", True)):
            cases.append(Case(f"{kind}_feature_fusion_b1_{h}x{w}_{label}it",
                              _setup(h, w, iters, forward_only=forward_only), repeats=1 if quick else 3,
                              units="samples", note="loss only, no gradient" if forward_only else note))
    h, w, iters = sizes[0]
    for name in ("raft_stereo", "image_fusion"):
        cases.append(Case(f"train_step_{name}_b1_{h}x{w}_{iters}it", _setup(h, w, iters, name),
                          repeats=1 if quick else 3, units="samples", note=note))
    return cases
