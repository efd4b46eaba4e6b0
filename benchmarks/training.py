"""Training benchmarks: jitted train steps built the way `training/loop.py` builds them.

Cases.  `configs/feature_fusion.py` gives the main task (bAFF fusion, schedule fusion,nir, hidden 128x3,
n_downsample 2, 3 GRU levels), the optimiser with its frozen parts (`fnet/`, `update_block/`, so only the
fusion, `conv_pyramid`, `cnet` and `context_zqr_convs` train) and the state donated to the step; the loss is
the one the release's step takes (the dense sequence loss alone: the recipe's LiDAR and photometric terms
are off).  Batch 1, fresh weights (no checkpoint), a synthetic batch: random RGB / NIR pairs, a random dense
disparity, all valid.  Two sizes: 160 x 352 with 4 iterations and 320 x 720 with 12 (24 GRU updates, every
one upsampled into the loss; the recipe itself trains with 7), each as full `train_step` rows in float32 and
in bfloat16 (the recipe's dtype: bfloat16 compute, float32 parameters, optimiser and losses) and a float32
`forward` row (the loss alone, no gradient).  Also the RAFT-Stereo fine-tuning step (`configs/raft_stereo.py`)
and the image-fusion step (`configs/image_fusion.py`, HSVNet through a frozen RAFT-Stereo) at 160 x 352,
4 iterations, in both dtypes.  `quick=True`: 64 x 96 and 2 iterations.  With `RGBNIR_RELEASE_SRC` set to a
clone of the authors' release, a `release_train_step_*` row (`benchmarks.release`) runs before ours;
with `RGBNIR_RAFT_STEREO_SRC` too (a princeton-vl/RAFT-Stereo clone), the fine-tuning and image-fusion rows
get theirs.

The state is donated, so the timed callable keeps it: each call feeds the state the previous call returned
(`_Stepper`); compilation goes through `lower(...).compile()` as `run_case` expects, so it is timed apart,
and runs as the trainer's does (`training/memory.compile_step`: the freed heap handed back and JAX's tracing
caches dropped before the first step).  XLA's
cost analysis counts the refinement loop's body once, so GFLOP/s is a lower bound.

Where the time goes (issue 11; jax.profiler traces, per-HLO-op times summed over both threads and mapped to
model paths through the ops' metadata; 2-core Intel Xeon (Sapphire Rapids, AVX-512 + AMX), XLA CPU with
YNNPACK):

  float32, before `rgbnir_jax.models.conv_vjp` (160 x 352 / 4 iterations, 7.5 s a step): 56 % the refinement
    loop's input-gradient convolutions, which JAX writes as transposed convolutions that XLA runs on its
    generic Eigen path inside a scan (3-8x the forward's cost).
  float32 now (160 x 352 / 4, 2.9 s): 35 % the encoders' forward (the frozen `fnet` at full resolution,
    batch 4, ~25 %), 26 % the loop's backward (gru08 input gradients 9 %), 23 % the loop's forward (gru08
    8.5 %), 10 % the top-level backward; XLA's float32 convolutions run at ~200 GFLOP/s where PyTorch's
    oneDNN reaches ~300, the whole gap to the release.
  bfloat16 now (320 x 720 / 4 iterations, 11.0 s): 38 % the encoders' forward (the frozen `fnet` 3.8 s, of
    which its full-resolution 64-channel layer1 1.7 s: XLA's float32 convolution, faster there than any
    bfloat16 kernel), 32 % the loop (gru08 13 %, flow and mask heads 7 %, convex upsampling's backward 2 %),
    9 % the top-level backward, 19 % unnamed elementwise and loop bookkeeping (the fusion's adaptive pooling
    ~2 %).  Fixed on the way: XLA's CPU backend stacked every bfloat16 residual of the scanned loop through
    a float32 copy of the whole stack per iteration (now kept as float32 / integer bits, `models.update`);
    the softmax of the convex upsampling ran its backward reductions as slow kernels (0.6 s -> 0.26 s,
    now written out over the 9 neighbours, `models.upsample`).
  RAFT-Stereo fine-tuning, bfloat16 (160 x 352 / 4, 4.1 s): 35 % the trainable encoders' backward (fnet's
    full-resolution layer1 and layer2.0 convolutions 0.55 s), 18 % their forward, 12 % the loop, and of the
    unnamed 33 % 0.39 s in reduce-window kernels.  Fixed on the way: XLA's own weight gradient inside the
    scanned loop was 40-150x slower than per-tap products, which now serve every stride-1 kernel (the step
    2.0x -> 1.14x the reference's).  Then (3.7 s traced -> 3.1 s): the reduce-windows were the convolutions'
    bias gradients, which JAX's transpose summed in bfloat16 (XLA rounds every partial sum, 4 % off, and
    runs them as a single-threaded tree of windows, 17 ms each at full resolution): now summed in float32
    (`models.layers.add_bias`); XLA's stride-2 gradients (layer2.0 / layer3.0 and their shortcuts: 3x3
    weight gradient 174 ms, input gradient 61 ms) are hand-written (`models.conv_vjp.strided_input_grad`);
    the update block's convolution inputs were stacked through float32 copies of the whole stack each
    iteration (now as bits, `models.residual_bits`); instance norm's gradient kept x - mean in float32
    (now x itself, `models.layers.instance_norm`: temps 1.08 -> 0.81 GB).  Now: fnet's backward 0.85 s and
    forward 0.42 s, the loop 0.70 s, cnet 0.48 s, and of 1.0 s unnamed fusions 0.25 s transposing g for the
    weight gradients ((N, H, W, Cout) -> (Cout, P)) and 0.14 s cutting out the per-tap windows: the
    per-tap formulation's own traffic, which XLA's CPU copies move at 2-4 GB/s.
  image fusion, bfloat16 (160 x 352 / 4, 3.7 s traced): HSVNet's frozen encoder on 4 full-resolution
    images 0.9 s (XLA's float32 convolutions at ~130 GFLOP/s; the release's oneDNN ran these ~1.5x faster
    inside its step), RAFT-Stereo's encoders forward and input-gradient backward 1.2 s, the loop 0.42 s
    (the release's loop took ~0.7 s).  The frozen encoders (HSVNet's, the feature-fusion fnet) now run their
    full-resolution layers in float32 (`BasicEncoder.stem_dtype`), which saves a bfloat16 round trip per
    activation (XLA's CPU backend rounds through float32 at every bfloat16 elementwise op).
  Other kernels for those full-resolution convolutions (one process, the candidates compiled with their own
    `compiler_options` and timed in turns; 4 x 160 x 352, 3x3, 64 -> 64): this jaxlib's oneDNN convolution
    rewriter is compiled out (`xla_cpu_experimental_onednn_custom_call` leaves the convolutions as they are);
    XLA's Eigen convolution (YNNPACK's convolution fusion off) is as fast as YNNPACK's (100 vs 103 ms float32);
    oneDNN's dot fusions (`xla_cpu_use_onednn`, INDIVIDUAL_DOT) are 1.1-1.5x faster than YNNPACK's float32
    products at the weight-gradient shapes but 2.5-3x slower in bfloat16; Winograd F(2x2, 3x3) and F(4x4, 3x3)
    in float32 are 1.4-2.2x slower than XLA's convolution (their transforms run on XLA's elementwise kernels).
  Two cores against one (`taskset -c 0`): the fine-tuning step takes 3.77 s on one core and 2.5-2.6 s on two
    (1.45x), the reference's 5.3 s and 2.6 s (2.0x; its two threads pinned to one core).  Less work, less
    parallel: the weight gradients' products have a (Cout, Cin) = 64 x 64 output, which YNNPACK does not split
    (it splits the output, not the P-long contraction: 64 x 112640 x 64 in bfloat16 takes 2.9 ms on one core
    or two), and the full-resolution ones are memory-bound (~9 GB/s of operands).  Tried and slower for
    3x3 64 -> 64 at 2 x 160 x 352 (93 ms now): P split into independent halves or quarters (85-102 ms), a scan
    over bands of 2-16 rows with per-tap or im2col products (117-164 ms), one im2col product (203 ms), windows
    as contiguous slices of the flattened padded rows (125 ms); the scheduler flags
    (`xla_cpu_scheduler_type=CPU_SCHEDULER_TYPE_CONCURRENCY_OPTIMIZED`) change nothing.
  Page faults: each step maps its temporary buffer (774 MB at 160 x 352 / 4) afresh, 200k minor faults and
    0.4 s of system time a step.  glibc settings that keep it mapped (`MALLOC_ARENA_MAX=1`,
    `MALLOC_MMAP_MAX_=0`, a high trim threshold) remove the faults but not the time (2.535 vs 2.532 s,
    interleaved) and raise the peak RSS from 1.89 to 2.61 GB; transparent huge pages for the heap
    (`GLIBC_TUNABLES=glibc.malloc.hugetlb=1`) ran 1.7x slower beside another process (compaction stalls).

Where the memory goes (160 x 352 / 4, bfloat16: the process's resident set by stage, XLA's buffer
assignment and live ranges from `--xla_dump_to`): importing jax and the trainer's libraries 0.27 GB; the
backend, parameters and AdamW moments 0.23 GB; the compiled program 0.22 GB; the step's temporaries
0.35 GB, peaking inside the refinement loop's forward (the loop's stacked residuals, the encoders'
residuals).  Fixed on the way: every weight gradient's nine windows were widened to float32 and built in the
forward pass (0.24 GB of a 0.67 GB peak, `models.conv_vjp.weight_grad`); the fusion's float32 residuals
(0.07 GB, now recomputed, `models.feature_fusion`); compilation peaked at 2.1 GB with XLA's MLIR fusion
emitters (1.1 GB with its classic ones) and its leftovers stayed under the first step
(`training/memory.py`).
"""

from __future__ import annotations

import importlib.util
import pathlib

import jax
import numpy as np

from benchmarks.common import Case
from benchmarks.release import (image_fusion_step_setup, raft_stereo_source, raft_stereo_step_setup,
                                     release_source, release_step_setup)
from rgbnir_jax.training import sharding
from rgbnir_jax.training.config import procedural_source, validate
from rgbnir_jax.training.loop import build_training
from rgbnir_jax.training.memory import compile_step

CONFIG_DIR = pathlib.Path(__file__).resolve().parents[1] / "configs"
CONFIG_PATH = CONFIG_DIR / "feature_fusion.py"


def _base_config(name: str = "feature_fusion"):
    spec = importlib.util.spec_from_file_location(f"_{name}_config", CONFIG_DIR / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.get_config()


def _config(h: int, w: int, iters: int | None, name: str = "feature_fusion", dtype: str = "float32"):
    """configs/<name>.py at batch 1 on an (h, w) crop, on procedural data (no dataset folders needed), fresh
    weights (timing does not depend on their values), in `dtype`.  The feature-fusion step takes the loss the
    release's step takes (the sequence loss alone; the recipe adds its LiDAR and photometric terms)."""
    cfg = _base_config(name)
    cfg.compute_dtype = dtype
    if name == "feature_fusion":
        cfg.loss.lidar_weight = 0.0
        cfg.loss.photometric_weight = 0.0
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
        "rgb_left_clean": rgb_left, "rgb_right_clean": np.roll(rgb_left, -8, axis=2),  # the image-fusion target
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
    def __init__(self, step_fn, args, owner):
        self._step_fn, self._args, self._owner = step_fn, args, owner

    def compile(self):
        return _Compiled(compile_step(self._step_fn, *self._args), self._owner)  # as the trainer compiles it


class _Stepper:
    """`step_fn(state, batch)` (jitted, state donated) seen as `fn(batch)` with `.lower`, for `run_case`."""

    def __init__(self, step_fn, state):
        self.step_fn, self.state = step_fn, state

    def lower(self, batch):
        return _Lowered(self.step_fn, (self.state, batch), self)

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
    sizes = [(64, 96, 2)] if quick else [(160, 352, 4), (320, 720, 12)]  # issue 11's two cases
    release = None if quick else release_source()
    cases = []
    note = "jit(train_step), state donated and threaded; fresh weights, synthetic batch"
    repeats = 1 if quick else 3
    for h, w, iters in sizes:
        tag = f"b1_{h}x{w}_{iters}it"
        if release is not None:
            cases.append(Case(f"release_train_step_feature_fusion_{tag}", release_step_setup(release, h, w, iters),
                              repeats=repeats, units="samples", note="the authors' PyTorch release, float32"))
        for dtype in ("float32", "bfloat16"):
            cases.append(Case(f"train_step_feature_fusion_{dtype}_{tag}", _setup(h, w, iters, dtype=dtype),
                              repeats=repeats, units="samples", note=note))
        cases.append(Case(f"forward_feature_fusion_float32_{tag}", _setup(h, w, iters, forward_only=True),
                          repeats=repeats, units="samples", note="loss only, no gradient"))
    h, w, iters = sizes[0]
    stereo = None if quick else raft_stereo_source()
    references = {  # run before ours, back to back, when the clones are named (`benchmarks.release`)
        "raft_stereo": stereo and (raft_stereo_step_setup(stereo, h, w, iters), "princeton-vl train_stereo step"),
        "image_fusion": stereo and release and (image_fusion_step_setup(release, stereo, h, w, iters),
                                                "the release's HSVNet step through princeton-vl RAFT-Stereo"),
    }
    for name in ("raft_stereo", "image_fusion"):
        if references[name]:
            ref_setup, ref_note = references[name]
            cases.append(Case(f"release_train_step_{name}_b1_{h}x{w}_{iters}it", ref_setup, repeats=repeats,
                              units="samples", note=f"{ref_note}, PyTorch float32"))
        for dtype in ("float32", "bfloat16"):
            cases.append(Case(f"train_step_{name}_{dtype}_b1_{h}x{w}_{iters}it", _setup(h, w, iters, name, dtype=dtype),
                              repeats=repeats, units="samples", note=note))
    return cases
