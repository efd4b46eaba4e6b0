r"""Fine-tune RAFT-Stereo (the standard architecture) with the reference recipe: AdamW 2e-4, weight decay 1e-5,
one-cycle linear schedule with 1 % warm-up, clip 1.0, frozen batch norm, 22 iterations, sequence loss.

    python train.py --config configs/raft_stereo.py --workdir out/raft_stereo \
        --config.init_checkpoint=checkpoints/raftstereo-sceneflow.pth --config.data.train.root=data/sceneflow
    # NIR stereo instead of RGB:  --config.raft_stereo.modality=nir ; mixed precision:  --config.compute_dtype=bfloat16

Data: a SceneFlow folder rendered to RGB-NIR on the fly, a fresh render per epoch (`data.render = "per_epoch"`,
the base config's: the paper's dynamic augmentation), random crops (320, 704) (ours).
"""

from rgbnir_jax.training.config import base_config, folder_source


def get_config():
    c = base_config("raft_stereo")
    c.model.hidden_dims = (128, 128, 128)
    c.model.n_downsample = 2
    c.model.n_gru_layers = 3
    c.init_checkpoint = ""
    c.train_iters = 22
    c.num_steps = 200_000
    c.batch_size = 8
    c.seed = 0
    c.log_every = 100
    c.checkpoint_every = 5_000
    c.data.train = folder_source("data/sceneflow")
    c.data.crop = (320, 704)
    return c
