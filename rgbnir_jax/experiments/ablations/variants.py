"""What each ablation of `rgbnir_jax.experiments.ablations` trains: its variants, the paper's numbers beside them,
and the two budgets (default and `--quick`).

Every variant is `configs/demo_feature_fusion.py` (the feature-fusion recipe at CPU size) with one change:
- `schedules` (paper Table 3): `FeatureFusionConfig.schedule` from the release's `alter_option` names
  (`models.config.ALTER_OPTIONS`): Fusion, Origin, Mixed, Nir;
- `fusions`: `FeatureFusionConfig.fusion` over `models.attention.FUSIONS` (bAFF, AFF, iAFF, ConCat, add, mul, weight);
- `encoder` (the supplement's start checkpoint): the small demo RAFT-Stereo, random weights, and every released
  `raftstereo-*.pth` in `checkpoints/` (with the released architecture; not the realtime one, whose shared
  backbone the feature-fusion model refuses).
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any, Callable

from rgbnir_jax.evaluation.paper_numbers import ABLATION_TABLES
from rgbnir_jax.models.attention import FUSIONS
from rgbnir_jax.models.config import ALTER_OPTIONS, RAFTStereoConfig

REPO = pathlib.Path(__file__).resolve().parents[3]
BASE_CONFIG = REPO / "configs" / "demo_feature_fusion.py"
CHECKPOINTS = REPO / "checkpoints"
DEMO_RAFT = CHECKPOINTS / "small" / "raft_stereo.npz"  # the small model that configs/demo_feature_fusion.py fits

# The supplement's three ablation tables, whole, keyed by the variant names below (AFF, iAFF, the demo and the
# random start have no paper row)
PAPER_LABEL = "paper, real test set: MAE (m) / RMSE (m) / delta1 / delta2 / delta3"
PAPER = {ablation: table.rows for ablation, table in ABLATION_TABLES.items()}
PAPER_ROW_NAMES = {  # the paper's wording of each alternation (reference-notes.md section 6)
    "Fusion": "fused volume only", "Origin": "RGB-NIR alternation", "Mixed": "fused-RGB-NIR",
    "Nir": "fused-NIR (the paper's choice)",
}


@dataclasses.dataclass(frozen=True)
class Budget:
    """How much each variant trains (steps, batch, crop (H, W px), train_iters, on `scenes` procedural scenes of
    `scene_size`) and what it is evaluated on (`eval_frames` scenes per condition of `eval_conditions` of the
    held-out `ProceduralSequence` of `eval_size`, seed `eval_seed`, with `eval_iters` iterations).  smoke: a
    test of the driver, whose table says so and leaves the paper's column out."""

    steps: int
    batch: int
    crop: tuple[int, int]
    train_iters: int
    scenes: int
    scene_size: tuple[int, int]
    eval_frames: int
    eval_size: tuple[int, int]
    eval_iters: int
    eval_conditions: tuple[str, ...] = ("day", "night", "indoor", "dark-indoor")
    eval_seed: int = 1000
    smoke: bool = False


# Default: the demo recipe's own budget (configs/demo_feature_fusion.py), evaluated on 2 held-out scenes per
# condition with its 4 inference iterations: our choice, not the paper's; it ranks variants only roughly.
DEFAULT_BUDGET = Budget(steps=300, batch=4, crop=(40, 72), train_iters=2, scenes=96, scene_size=(48, 80),
                        eval_frames=2, eval_size=(48, 80), eval_iters=4)
# --quick: a smoke test of the driver, not a measurement (one scene per condition: the full run's columns)
QUICK_BUDGET = Budget(steps=2, batch=2, crop=(32, 48), train_iters=1, scenes=4, scene_size=(40, 56),
                      eval_frames=1, eval_size=(32, 48), eval_iters=1, smoke=True)
QUICK_VARIANTS = {"schedules": ("Nir", "Fusion"), "fusions": ("bAFF", "add"), "encoder": ("demo", "random")}


@dataclasses.dataclass(frozen=True)
class Variant:
    """One row: `name`, a line saying what it changes, and `apply(config)` making the change in place."""

    name: str
    describe: str
    apply: Callable[[Any], None]


def _schedule(option: str) -> Variant:
    def apply(c):
        c.model.schedule = ALTER_OPTIONS[option]
    return Variant(option, f"schedule {'+'.join(ALTER_OPTIONS[option])} ({PAPER_ROW_NAMES[option]})", apply)


FUSION_BN_PATTERN = r"/\w+_bn\d/"  # the recipe's frozen pattern for the MS-CAM fusions' batch norms


def _fusion(name: str) -> Variant:
    def apply(c):
        c.model.fusion = name
        if name not in ("bAFF", "AFF", "iAFF"):  # no MS-CAM, no batch norms: the pattern would match nothing
            c.frozen = tuple(p for p in c.frozen if p != FUSION_BN_PATTERN)
    return Variant(name, f"fusion {name}", apply)


def _released_architecture(c) -> None:
    # The released standard RAFT-Stereo checkpoints' architecture (RAFTStereoConfig's defaults, reference notes
    # section 1), keeping the recipe's iterations.
    for field in ("hidden_dims", "n_downsample", "n_gru_layers", "corr_levels", "corr_radius"):
        c.model[field] = getattr(RAFTStereoConfig(), field)


def encoder_variants(checkpoints: pathlib.Path = CHECKPOINTS) -> list[Variant]:
    """demo, random and one variant per `raftstereo-*.pth` in `checkpoints` (realtime excluded, module doc)."""

    def demo(c):
        c.init_checkpoint = str(DEMO_RAFT)

    def random(c):
        # a random encoder cannot stay frozen (it would never learn to match), so everything trains
        c.init_checkpoint, c.allow_random_init, c.frozen = "", True, ()

    out = [Variant("demo", f"start from the small demo RAFT-Stereo ({DEMO_RAFT.relative_to(REPO)})", demo),
           Variant("random", "random start, nothing frozen", random)]
    for path in sorted(pathlib.Path(checkpoints).glob("raftstereo-*.pth")):
        if "realtime" in path.name:
            continue

        def released(c, path=path):
            _released_architecture(c)
            c.init_checkpoint = str(path)
        out.append(Variant(path.name, f"start from {path.name} (released architecture)", released))
    return out


def variants(ablation: str) -> list[Variant]:
    """The variants of `ablation` (`schedules`, `fusions` or `encoder`), in the paper's order."""
    if ablation == "schedules":
        return [_schedule(o) for o in ("Fusion", "Origin", "Mixed", "Nir")]  # Table 3's row order
    if ablation == "fusions":
        return [_fusion(n) for n in FUSIONS]
    if ablation == "encoder":
        return encoder_variants()
    raise ValueError(f"ablation must be one of {ABLATIONS}, got {ablation!r}")


ABLATIONS = ("schedules", "fusions", "encoder")


def apply_budget(c, budget: Budget) -> None:
    """Set `budget`'s training part on config `c` (in place)."""
    c.num_steps = budget.steps
    c.batch_size = budget.batch
    c.data.crop = tuple(budget.crop)
    c.train_iters = budget.train_iters
    c.data.train.num_scenes = budget.scenes
    c.data.train.height, c.data.train.width = budget.scene_size
    c.checkpoint_every = budget.steps
    c.log_every = max(1, min(c.log_every, budget.steps))
