"""RAFT-Stereo on RGB trained on the project's own RGB-NIR renders: the first of the three models of
`python -m rgbnir_jax.experiments.ordering` (learned models that beat SGBM, and the paper's ordering in
miniature), whose weights `--publish` makes the demo weights (checkpoints/demo/).  Not the paper's weights.
The experiment trains it as
`train.py --config configs/ordering_raft_stereo.py --workdir out/ordering/raft_stereo`, its weights extracted to
`out/ordering/weights/raft_stereo.npz` (float16).

Data and architecture: `configs/ordering_recipe.py` (world-like renders at 240 x 320 under the four lighting
conditions and the SceneFlow samples; hidden 64, 1/8 features, 2 GRU levels).
Recipe: the RAFT-Stereo recipe's optimiser (AdamW, one-cycle, clip 1.0) at learning rate 4e-4 (reference notes
Sec. 7), batch 4, crops 160 x 224 of the 240 x 320 renders (the evaluation's scale), 8 train iterations, 3000
steps (about 3 hours on 2 CPU cores: the budget of a demo model).  The paper's RAFT-Stereo is pretrained on
real RGB photographs, which is why it copes with grey, NIR-like inputs; this one gets what such a model has
seen, without the evaluation's NIR renders: RAFT-Stereo's colour jitter of the RGB pair plus random grayscale
and per-channel gains (`data.color_augment`, rgbnir_jax/data/color_augment.py).
"""

from configs.ordering_recipe import ARCHITECTURE, ordering_data
from rgbnir_jax.training.config import base_config


def get_config():
    c = base_config("raft_stereo")
    c.model.update(ARCHITECTURE)
    c.train_iters = 8
    c.num_steps = 3000
    c.batch_size = 4
    c.log_every = 20
    c.checkpoint_every = 100
    c.keep_checkpoints = 2
    c.optim.learning_rate = 4e-4
    ordering_data(c, seed=0)
    c.data.color_augment = True  # grayscale, per-channel gains, colour jitter of the RGB pair (module doc)
    return c
