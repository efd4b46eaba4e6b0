"""Each recipe learns: the demo configs (configs/demo_*.py, the recipes at CPU size), shortened, lower their
loss on the project's procedural data.  The full runs and their numbers: README, Training."""

from __future__ import annotations

import numpy as np
import pytest

from rgbnir_jax.training.config import procedural_source
from rgbnir_jax.training.loop import train
from train_helpers import REPO, load_config

DEMO_RAFT = str(REPO / "checkpoints" / "small" / "raft_stereo.npz")


def _short(name: str, steps: int):
    c = load_config(name)
    c.num_steps, c.log_every, c.checkpoint_every, c.progress = steps, 1, steps, False
    c.batch_size = 2
    c.data.train = procedural_source(num_scenes=6, height=32, width=48, seed=3, render=True)
    c.data.crop = (32, 48)
    if name == "demo_feature_fusion":
        c.init_checkpoint = DEMO_RAFT
    if name == "demo_image_fusion":
        c.image_fusion.stereo_checkpoint = DEMO_RAFT
    return c


@pytest.mark.parametrize("name, steps", [("demo_raft_stereo", 24), ("demo_feature_fusion", 16),
                                         ("demo_image_fusion", 16)])
def test_recipe_lowers_its_loss(name, steps, tmp_path):
    history = train(_short(name, steps), tmp_path)
    # the image fusion's own part is the photometric loss; its disparity loss runs through a frozen network
    key = "image_loss" if name == "demo_image_fusion" else "loss"
    losses = np.array([r[key] for r in history])
    assert len(losses) == steps and np.all(np.isfinite(losses))
    k = steps // 4
    assert losses[-k:].mean() < 0.95 * losses[:k].mean(), losses
