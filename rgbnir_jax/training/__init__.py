"""Training: losses, the jitted step, checkpoints, sharding, logging and the loop behind `train.py`.

    from rgbnir_jax.training.loop import train
    train(config, workdir)   # config: an ml_collections.ConfigDict from configs/*.py
"""
