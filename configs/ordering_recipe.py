"""What the three models of `python -m rgbnir_jax.experiments.ordering` share (configs/ordering_*.py, the next
demo weights): the RAFT-Stereo architecture, the training size and the data.  Configuration, not library code:
the configs import it as `configs.ordering_recipe` (from the repository root, where train.py and the
experiments run); nothing in `rgbnir_jax` imports it.

Data: world-like procedural scenes (`style="world"`: disparities up to a third of the width, slanted and curved
surfaces, thin structures, natural-image textures, photometrically different views:
`acquisition/synthetic/world.py`, which gives each choice's reason) with the released rig's lighting model,
rendered at the default evaluation sequence's 240 x 320 under the four lighting conditions in turn (a fresh
render per epoch: the paper's dynamic augmentation), plus the SceneFlow
sample frames of `$RGBNIR_SHARED/data/sceneflow_sampler` (else ../shared; left out when absent) rendered the
same way, 1 item in 10.  Crops 160 x 224 of the renders: the evaluation's scale, a smaller window.
Architecture: hidden 64, features at 1/8 (n_downsample 3: 30 x 40 cells at 240 x 320; 1/4 would put the default
evaluation over its time budget, docs/performance.md "Sizing the ordering models"), 2 GRU levels, 4 correlation levels of radius 4, separate feature and context
encoders (the feature-fusion model starts from it, and shares its fnet with HSVNet's start).
"""

from __future__ import annotations

import os

import ml_collections

from rgbnir_jax.training.config import folder_source, procedural_source

__all__ = ["ARCHITECTURE", "SIZE", "CROP", "sceneflow_sampler", "ordering_data"]

SIZE = (240, 320)  # the default evaluation sequence's (rgbnir_jax/evaluation/sequence.py DEFAULT_SIZE)
CROP = (160, 224)
NUM_SCENES = 4096
SCENEFLOW_WEIGHT = 0.1
ARCHITECTURE = dict(hidden_dims=(64, 64, 64), n_downsample=3, n_gru_layers=2, corr_levels=4, corr_radius=4,
                    shared_backbone=False, valid_iters=12)


def sceneflow_sampler() -> str:
    """The SceneFlow sample frames of the shared folder ($RGBNIR_SHARED, else ../shared), or "" if absent."""
    root = os.path.join(os.environ.get("RGBNIR_SHARED", "../shared"), "data", "sceneflow_sampler")
    return root if os.path.isdir(root) else ""


def ordering_data(c: ml_collections.ConfigDict, *, seed: int) -> None:
    """Set `c.data` to the ordering models' data (module docstring), procedural scenes drawn from `seed`."""
    scenes = dict(num_scenes=NUM_SCENES, height=SIZE[0], width=SIZE[1], seed=seed, render=True, geometry="rig",
                  style="world")
    c.data.train = procedural_source(**scenes)
    if sceneflow_sampler():
        c.data.mixed = [procedural_source(**scenes, weight=1.0 - SCENEFLOW_WEIGHT),
                        folder_source(sceneflow_sampler(), weight=SCENEFLOW_WEIGHT)]
        c.data.first_epochs = 0
    c.data.crop = CROP
    c.data.augment = False
