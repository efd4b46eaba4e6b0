"""A small RAFT-Stereo on procedurally rendered RGB stereo pairs: trains on a 2-core CPU in a few minutes.
For tests and smoke runs.

    python train.py --config configs/tiny.py --workdir /tmp/tinyrun

Any key can be set from the command line, e.g. `--config.num_steps=20`.
"""

from rgbnir_jax.training.config import base_config, procedural_source


def get_config():
    c = base_config("raft_stereo")
    c.model.hidden_dims = (32, 32, 32)
    c.model.n_downsample = 3
    c.model.n_gru_layers = 1
    c.model.corr_levels = 2
    c.model.corr_radius = 4
    c.model.shared_backbone = True
    c.train_iters = 4
    c.num_steps = 300
    c.batch_size = 4
    c.seed = 0
    c.log_every = 10  # each logged row: the mean over those 10 steps
    c.checkpoint_every = 100
    c.keep_checkpoints = 2
    c.optim.learning_rate = 3e-4  # 1e-3 stalls after a few steps (clipped, noisy updates)
    c.data.train = procedural_source(num_scenes=64, height=48, width=80, seed=0, render=True)
    c.data.crop = (32, 64)
    c.data.augment = False
    return c
