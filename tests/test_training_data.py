"""The trainer's data from a config (issue 26 items 2, 3, 12): a render per epoch in the recipes and in
`train.py --check`, the clean target only where the task needs it, the release's mixture and frame as options."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from conftest import REPO_ROOT
from rgbnir_jax.training.config import base_config, folder_source, procedural_source, validate
from rgbnir_jax.training.data import describe_pipeline, make_training_pipeline


def recipe(name: str, options: str = ""):
    spec = importlib.util.spec_from_file_location(f"_cfg_{name}", REPO_ROOT / "configs" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.get_config(options) if options else module.get_config()


def small(task: str, **data):
    c = base_config(task)
    c.data.train = procedural_source(num_scenes=2, height=24, width=32, seed=1)
    c.data.crop, c.batch_size, c.num_steps = (24, 32), 2, 4  # whole frames: only the render changes
    c.data.update(data)
    return c


def test_the_training_pipeline_draws_a_new_render_each_epoch():
    c = small("raft_stereo", shuffle=False)
    it = iter(make_training_pipeline(c))
    epochs = [next(it) for _ in range(3)]  # 2 scenes, batch 2: one batch per epoch
    assert list(epochs[0]["frame_id"]) == list(epochs[1]["frame_id"]) == ["000000", "000001"]
    assert not np.array_equal(epochs[0]["rgb_left"], epochs[1]["rgb_left"])
    assert not np.array_equal(epochs[1]["nir_left"], epochs[2]["nir_left"])
    np.testing.assert_array_equal(epochs[0]["disparity"], epochs[2]["disparity"])
    assert "rgb_left_clean" not in epochs[0]  # raft_stereo never reads it
    c.data.render, c.data.renders_per_frame = "fixed", 2
    it = iter(make_training_pipeline(c))
    fixed = [next(it) for _ in range(3)]
    np.testing.assert_array_equal(fixed[0]["rgb_left"], fixed[2]["rgb_left"])  # epoch 2 reads render 0 again
    np.testing.assert_array_equal(fixed[1]["rgb_left"], epochs[1]["rgb_left"])  # render 1 is render 1


def test_the_clean_target_travels_for_image_fusion_and_is_required(tmp_path):
    from rgbnir_jax.data.sample import write_sample

    batch = next(iter(make_training_pipeline(small("image_fusion"))))
    assert batch["rgb_left_clean"].shape == batch["rgb_left"].shape == (2, 24, 32, 3)
    write_sample(tmp_path / "seq", frames=1, size=(24, 32), progress=False)  # released layout: no clean RGB
    c = small("image_fusion")
    c.data.mixed, c.data.first_epochs = [folder_source(str(tmp_path / "seq"))], 1
    with pytest.raises(ValueError, match=r"^config\.data\.mixed\.0: folder .*seq.* has no 'rgb_left_clean'"):
        make_training_pipeline(c)
    c = small("feature_fusion")  # the same folder is fine where no clean target is needed
    c.data.mixed = [folder_source(str(tmp_path / "seq"))]
    batch = next(iter(make_training_pipeline(c)))
    assert "rgb_left_clean" not in batch and batch["rgb_left"].shape == (2, 24, 32, 3)


def test_check_prints_the_render_policy_beside_the_augmentations():
    for name in ("feature_fusion", "image_fusion", "raft_stereo"):
        steps = describe_pipeline(recipe(name).data)
        assert "render: a fresh render per epoch (seed, epoch, frame): the paper's dynamic augmentation" in steps
    ff = describe_pipeline(recipe("feature_fusion").data)
    assert ff.index(next(s for s in ff if s.startswith("render:"))) < ff.index("random crop (540, 720)")
    data = recipe("image_fusion").data
    data.render = "fixed"
    assert "render: 10 fixed renders per frame" in " ".join(describe_pipeline(data))


def test_the_release_data_mix_and_frame_are_options():
    default, release = recipe("feature_fusion"), recipe("feature_fusion", "release_mix,release_crop")
    assert default.data.mix == "weights" and [s.weight for s in default.data.mixed] == [1.0, 1.0]
    assert release.data.mix == "concat"
    assert [(s.supervision, s.fraction) for s in release.data.mixed] == [("pseudo", 1.0), ("lidar", 0.5),
                                                                         ("lidar", 0.1)]
    assert tuple(release.data.crop) == (544, 736) and release.data.crop_mode == "centre"
    validate(release, check_paths=False)
    steps = describe_pipeline(release.data)
    assert "centre crop / pad to (544, 736) (the release's img_pad_np)" in steps
    assert any("concatenation" in s for s in steps)
    with pytest.raises(ValueError, match="release_mix"):
        recipe("feature_fusion", "relase_mix")


@pytest.mark.parametrize("key, value, message", [
    ("render", "sometimes", "config.data.render must be one of"),
    ("mix", "zip", "config.data.mix must be one of"),
    ("crop_mode", "middle", "config.data.crop_mode must be one of"),
    ("renders_per_frame", 0, "config.data.renders_per_frame must be a positive integer"),
])
def test_bad_data_choices_name_their_key(key, value, message):
    c = small("raft_stereo")
    c.data[key] = value
    with pytest.raises(ValueError, match=message):
        validate(c, check_paths=False)


def test_concat_mix_takes_sizes_not_weights():
    c = small("raft_stereo", mix="concat")
    c.data.mixed = [folder_source("x", weight=2.0)]
    with pytest.raises(ValueError, match=r"config\.data\.mixed\.0\.weight"):
        validate(c, check_paths=False)
    c.data.mixed = [folder_source("x", fraction=0.0)]
    with pytest.raises(ValueError, match=r"config\.data\.mixed\.0\.fraction"):
        validate(c, check_paths=False)
