r"""The feature-fusion model recipe (configs/feature_fusion.py: its freezing, schedule and losses), started from
the RAFT-Stereo of configs/ordering_raft_stereo.py and trained on its data (`configs/ordering_recipe.py`:
the rig's geometry, 240 x 320 renders under the four lighting conditions, crops 160 x 224).  The third model of
`python -m rgbnir_jax.experiments.ordering`, trained as
`train.py --config configs/ordering_feature_fusion.py --workdir out/ordering/feature_fusion`, its weights extracted to
`out/ordering/weights/feature_fusion.npz` (float16).

Departures from the recipe for a CPU demo: learning rate 2e-4 (the release's 1e-5 barely moves in a few hundred
steps), float32, batch 4, 4 iterations per volume (8 GRU updates, as its RAFT-Stereo trains), 1200 steps, and the
update block trains (the recipe freezes it, with `fnet` and the batch norms, which stay frozen): the release
freezes the update block of a RAFT-Stereo trained for hundreds of thousands of steps; this one had a few
thousand, and frozen it did not settle with the fused and NIR volumes (600 steps on the planar scenes gave
1.29 / 1.33 / 1.15 / 1.27 px day / night / indoor / dark indoor, and the EPE rose with inference iterations
past the trained 4 per volume; trained, 1.21 / 1.09 / 0.91 / 1.05 px).  No real LiDAR frames, so neither the
LiDAR loss nor the photometric auxiliary, which the recipe applies to real frames only, takes part.  No
disparity shift (the recipe's `data.disparity_shift`, which matches the real rig's principal-point offset: the
renders have none).
"""

from configs.ordering_recipe import ARCHITECTURE, ordering_data
from rgbnir_jax.training.config import base_config


def get_config():
    c = base_config("feature_fusion")
    c.model.update(dict(ARCHITECTURE, fusion="bAFF", schedule=("fusion", "nir"), valid_iters=6))
    c.init_checkpoint = "out/ordering/weights/raft_stereo.npz"  # the first model's weights
    c.frozen = (r"^fnet/", r"^cnet/.*/norm\d/", r"/\w+_bn\d/")  # configs/feature_fusion.py's, the update block trains
    c.memory.per_image_encoder = True  # fnet is frozen: one image at a time
    c.loss.weighting = "paper"  # configs/feature_fusion.py
    c.train_iters = 4  # x 2 volumes
    c.num_steps = 1200
    c.batch_size = 4
    c.log_every = 20
    c.checkpoint_every = 100
    c.keep_checkpoints = 2
    c.optim.learning_rate = 2e-4
    ordering_data(c, seed=1)
    return c
