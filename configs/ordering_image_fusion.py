r"""HSVNet trained as configs/image_fusion.py trains it (photometric loss to the clean RGB the rendered frame
came from, plus the disparity loss through the frozen RAFT-Stereo of configs/ordering_raft_stereo.py), on its data
(`configs/ordering_recipe.py`: the rig's geometry, 240 x 320 renders under the four lighting conditions,
crops 160 x 224).  The second model of `python -m rgbnir_jax.experiments.ordering`, trained as
`train.py --config configs/ordering_image_fusion.py --workdir out/ordering/image_fusion`, its weights extracted to
`out/ordering/weights/image_fusion.npz` (float16).

As the recipe (configs/image_fusion.py, the paper): start "raft_fnet" (the encoder from the frozen RAFT-Stereo's
fnet), the instance-norm encoder (`encoder_norm = "instance"`), the photometric loss to the clean RGB plus the
disparity L1 on the last prediction, weights 1 and 1.  Departures for a CPU demo: the encoder trains too (the
RAFT-Stereo's fnet works at 1/8, HSVNet's at 1/4, so its weights are a start, not a finished encoder) except
its full-resolution stem (`conv1`, `layer1`: with `n_downsample` 2 they run on every input pixel, and their
backward pass was most of the step), both views in the photometric loss, learning rate 2e-4 (the release's
1e-6 barely moves in a few hundred steps), float32, batch 4, 8 RAFT-Stereo iterations, 400 steps.
"""

from configs.ordering_recipe import ARCHITECTURE, ordering_data
from rgbnir_jax.training.config import base_config


def get_config():
    c = base_config("image_fusion")
    c.model.update({k: v for k, v in ARCHITECTURE.items() if k != "valid_iters"})  # the frozen RAFT-Stereo's
    c.image_fusion.stereo_checkpoint = "out/ordering/weights/raft_stereo.npz"  # the first model's weights
    c.image_fusion.image_weight = 1.0  # configs/image_fusion.py (the paper adds its two terms)
    c.image_fusion.disparity_predictions = "last"  # configs/image_fusion.py (the paper's L_gt)
    c.image_fusion.start = "raft_fnet"  # configs/image_fusion.py (the paper)
    c.image_fusion.encoder_norm = "instance"  # configs/image_fusion.py (the paper's encoder table)
    c.image_fusion.photometric = "paper"  # configs/image_fusion.py
    c.image_fusion.photometric_views = "both"
    c.loss.weighting = "paper"
    c.frozen = (r"^stereo/", r"/\w+_bn\d/", r"^fusion/encoder/(conv1|norm1|layer1\.\d)/")  # the stem: module doc
    c.train_iters = 8
    c.num_steps = 400
    c.batch_size = 4
    c.log_every = 20
    c.checkpoint_every = 50
    c.keep_checkpoints = 2
    c.optim.learning_rate = 2e-4
    c.optim.weight_decay = 0.0
    ordering_data(c, seed=2)
    return c
