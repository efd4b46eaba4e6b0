"""The schema every training config follows (`base_config()`), and `validate(config)`: every key, value and
path is checked before anything is compiled, with an error that names the key."""

from __future__ import annotations

import pathlib

import ml_collections

__all__ = ["base_config", "procedural_source", "folder_source", "validate"]

REQUIRED = ("num_steps", "batch_size", "seed", "log_every", "checkpoint_every")


def procedural_source(*, num_scenes: int = 64, height: int = 64, width: int = 96, seed: int = 0,
                      render: bool = True) -> ml_collections.ConfigDict:
    return ml_collections.ConfigDict(dict(kind="procedural", num_scenes=num_scenes, height=height, width=width,
                                          seed=seed, render=render, root="", lidar=False, weight=1.0))


def folder_source(root: str, *, lidar: bool = False, weight: float = 1.0) -> ml_collections.ConfigDict:
    return ml_collections.ConfigDict(dict(kind="folder", root=root, lidar=lidar, weight=weight, num_scenes=0,
                                          height=0, width=0, seed=0, render=False))


def base_config() -> ml_collections.ConfigDict:
    """Every key a config may set, with the RAFT-Stereo recipe's defaults."""
    c = ml_collections.ConfigDict()
    c.task = "raft_stereo"            # raft_stereo | feature_fusion | image_fusion
    c.model = ml_collections.ConfigDict()  # fields of RAFTStereoConfig / FeatureFusionConfig
    c.modality = "rgb"                # raft_stereo: which images it matches (rgb | nir)
    c.fusion_stats = "batch"          # fusion batch-norm statistics: batch | sample
    c.init_checkpoint = ""            # .pth / .npz / .safetensors / orbax dir of the trained model, or fresh
    c.stereo_checkpoint = ""          # image_fusion: the frozen RAFT-Stereo
    c.frozen = ()                     # regexes of parameter paths that do not train
    c.trainable = ()                  # if given, only matching parameters train
    c.compute_dtype = "float32"       # or bfloat16 (mixed precision: float32 parameters and losses)
    c.train_iters = 22                # refinement iterations in training
    c.num_steps = 200_000
    c.batch_size = 8                  # global batch (all devices, all processes)
    c.accum_steps = 1                 # gradient accumulation: micro-batches per update
    c.seed = 0
    c.log_every = 100                 # logged metrics: means over the steps since the previous log
    c.checkpoint_every = 10_000
    c.keep_checkpoints = 3
    c.stop_after_steps = 0            # > 0: stop (without saving) after that many steps, to test resumes
    c.progress = True
    c.optim = ml_collections.ConfigDict(dict(learning_rate=2e-4, weight_decay=1e-5, warmup_fraction=0.01,
                                             clip_norm=1.0, extra_schedule_steps=100))
    c.loss = ml_collections.ConfigDict(dict(gamma=0.9, max_disparity=700.0, lidar_weight=0.0, lidar_radius=5,
                                            lidar_max_points=4096, photometric_weight=0.0, image_weight=1.0,
                                            disparity_weight=1.0))
    c.degrade = ml_collections.ConfigDict(dict(min_exposure=0.1, max_noise=8.0))
    c.data = ml_collections.ConfigDict(dict(train=procedural_source(), mixed=[], first_epochs=1,
                                            crop=(320, 720), augment=True, shuffle=True, workers=0))
    c.distributed = ml_collections.ConfigDict(dict(coordinator_address="", num_processes=0, process_id=-1))
    return c


def _check_keys(cfg, ref, prefix=""):
    for key in cfg.keys():
        name = f"{prefix}{key}"
        if key not in ref:
            raise KeyError(f"unknown config key {name!r} (known: {sorted(ref.keys())})")
        if isinstance(ref[key], ml_collections.ConfigDict) and key not in ("model",) and \
                not (prefix == "data." and key == "train"):
            if not isinstance(cfg[key], ml_collections.ConfigDict):
                raise TypeError(f"config key {name!r} must be a ConfigDict")
            _check_keys(cfg[key], ref[key], name + ".")


def validate(cfg) -> None:
    """Raise KeyError / ValueError / FileNotFoundError on a bad key, value or path (nothing compiled yet)."""
    ref = base_config()
    _check_keys(cfg, ref)
    for key in REQUIRED:
        if key not in cfg:
            raise KeyError(f"config lacks the required key {key!r}")
    for key in ("num_steps", "batch_size", "log_every", "checkpoint_every", "accum_steps", "train_iters"):
        if int(cfg.get(key, 1)) < 1:
            raise ValueError(f"config.{key} must be a positive integer, got {cfg[key]}")
    from rgbnir_jax.training.tasks import TASKS

    if cfg.task not in TASKS:
        raise ValueError(f"config.task must be one of {sorted(TASKS)}, got {cfg.task!r}")
    if cfg.modality not in ("rgb", "nir"):
        raise ValueError(f"config.modality must be 'rgb' or 'nir', got {cfg.modality!r}")
    if cfg.compute_dtype not in ("float32", "bfloat16"):
        raise ValueError(f"config.compute_dtype must be 'float32' or 'bfloat16', got {cfg.compute_dtype!r}")
    if cfg.fusion_stats not in ("batch", "sample"):
        raise ValueError(f"config.fusion_stats must be 'batch' or 'sample', got {cfg.fusion_stats!r}")
    if cfg.batch_size % cfg.accum_steps:
        raise ValueError(f"config.batch_size {cfg.batch_size} is not a multiple of accum_steps {cfg.accum_steps}")
    factor = _check_model(cfg).downsample_factor
    crop = tuple(cfg.data.crop)
    if len(crop) != 2 or any(int(s) % factor for s in crop):
        raise ValueError(f"config.data.crop must be (height, width), multiples of 2**n_downsample = {factor}, "
                         f"got {crop}")
    for key in ("init_checkpoint", "stereo_checkpoint"):
        if cfg[key] and not pathlib.Path(cfg[key]).exists():
            raise FileNotFoundError(f"config.{key}: {cfg[key]!r} does not exist")
    from rgbnir_jax.training.data import check_paths

    check_paths(cfg.data)


def _check_model(cfg):
    from rgbnir_jax.config import RAFTStereoConfig
    from rgbnir_jax.feature_fusion_config import FeatureFusionConfig

    kind = FeatureFusionConfig if cfg.task == "feature_fusion" else RAFTStereoConfig
    fields = kind.__dataclass_fields__
    unknown = sorted(set(cfg.model.keys()) - set(fields))
    if unknown:
        raise KeyError(f"unknown config.model keys {unknown} for {kind.__name__} (known: {sorted(fields)})")
    try:
        return kind(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.model.to_dict().items()})
    except (TypeError, ValueError) as e:
        raise ValueError(f"config.model: {e}") from None
