"""The trainer's data from a config: a render per epoch in the recipes and in `train.py --check`, the clean
target only where the task needs it (and shifted with the inputs), the release's mixture and frame as options,
SceneFlow subsets per source with the vertical stretch per subset, captured frames for the image fusion as an
option, and what `train.py --check` says of each recipe."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import REPO_ROOT
from rgbnir_jax.training.config import base_config, folder_source, procedural_source, validate
from rgbnir_jax.training.data import make_training_pipeline
from rgbnir_jax.training.describe import describe_pipeline
from train_helpers import load_config as recipe, train_command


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
    default, release = recipe("feature_fusion"), recipe("feature_fusion", "release_mix,pseudo_gt,release_crop")
    assert default.data.mix == "weights" and [s.weight for s in default.data.mixed] == [1.0, 1.0]
    assert release.data.mix == "concat"
    assert [(s.supervision, s.fraction, s.subsets) for s in release.data.mixed] == [
        ("pseudo", 1.0, ("driving", "flyingthings3d")), ("lidar", 0.5, ("driving",)), ("lidar", 0.1, ("flyingthings3d",))]
    assert tuple(release.data.crop) == (544, 736) and release.data.crop_mode == "centre"
    validate(release, check_paths=False)
    steps = describe_pipeline(release.data)
    assert "centre crop / pad to (544, 736) (the release's img_pad_np)" in steps
    assert any("concatenation" in s for s in steps)
    with pytest.raises(ValueError, match="release_mix"):
        recipe("feature_fusion", "relase_mix")
    with pytest.raises(ValueError, match="release_loss"):
        recipe("image_fusion", "release")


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


def test_a_training_batch_shifts_the_inputs_and_the_target_together():
    """The image-fusion recipe turns the release's disparity shift on (ddp_hsv_color.py shift_filter=True); on
    unrendered scenes the input RGB is the clean RGB, so after the shift they must still be equal."""
    c = recipe("image_fusion")
    assert c.data.disparity_shift
    c.data.train = procedural_source(num_scenes=2, height=24, width=32, seed=1, render=False)
    c.data.crop, c.batch_size, c.num_steps, c.data.shuffle = (24, 32), 2, 4, False
    shifted = next(iter(make_training_pipeline(c)))
    c.data.disparity_shift = False
    plain = next(iter(make_training_pipeline(c)))
    np.testing.assert_array_equal(plain["rgb_left"], plain["rgb_left_clean"])  # the same images before the shift
    for side in ("left", "right"):
        np.testing.assert_array_equal(shifted[f"rgb_{side}"], shifted[f"rgb_{side}_clean"])
        assert np.abs(shifted[f"rgb_{side}"].astype(int) - plain[f"rgb_{side}"]).mean() > 1  # it moved
    assert shifted["disparity"].max() < plain["disparity"].max()


def _sceneflow_scene(folder, seed: int, size=(32, 48)):
    """A tiny SceneFlow scene folder: one frame, a textured plane at 2 px."""
    from rgbnir_jax.data import write_pfm, write_png

    h, w = size
    texture = np.random.default_rng(seed).integers(0, 256, (h, w + 2, 3), dtype=np.uint8)
    write_png(folder / "RGB_cleanpass" / "left" / "0000.png", texture[:, :w])
    write_png(folder / "RGB_cleanpass" / "right" / "0000.png", texture[:, 2:])
    (folder / "disparity").mkdir(parents=True)
    write_pfm(folder / "disparity" / "0000.pfm", np.full((h, w), 2.0, np.float32))


def test_sceneflow_subsets_per_source_and_the_vertical_stretch_per_subset(tmp_path):
    from rgbnir_jax.data.sceneflow import SceneFlowDataset, scene_subset

    root = tmp_path / "sceneflow"
    for i, name in enumerate(("Driving", "FlyingThings3D", "Monkaa")):
        _sceneflow_scene(root / name / "scene_a", i)
    assert [scene_subset(s) for s, _ in SceneFlowDataset(root).frames] == ["driving", "flyingthings3d", "monkaa"]
    c = small("raft_stereo", shuffle=False, crop=(32, 48))
    c.data.train = folder_source(str(root))  # the paper's two by default
    plain = next(iter(make_training_pipeline(c)))
    assert sorted(plain["subset"]) == ["driving", "flyingthings3d"]
    c.data.vertical_crop_resize = ("driving",)  # the release's Driving-only stretch
    stretched = next(iter(make_training_pipeline(c)))
    for row, subset in enumerate(plain["subset"]):
        same = np.array_equal(stretched["rgb_left"][row], plain["rgb_left"][row])
        assert same == (subset != "driving"), subset
    assert any("vertical crop-resize of SceneFlow driving frames" in s for s in describe_pipeline(c.data))
    c.data.train = folder_source(str(root), subsets=("monkaa",))
    assert list(next(iter(make_training_pipeline(c)))["subset"]) == ["monkaa", "monkaa"]
    c.data.train = folder_source(str(root), subsets=("kitti",))
    with pytest.raises(ValueError, match=r"config\.data\.train\.subsets: .*'kitti'"):
        validate(c, check_paths=False)
    c.data.train, c.data.vertical_crop_resize = folder_source(str(root)), ("drivng",)
    with pytest.raises(ValueError, match=r"config\.data\.vertical_crop_resize"):
        validate(c, check_paths=False)


def _captured(folder, frames: int = 2, size=(24, 32)):
    """A released-layout sequence of captured frames: images and LiDAR points, no dense ground truth."""
    from acquisition.synthetic import procedural_scene
    from rgbnir_jax.data import layout
    from rgbnir_jax.data.sample import lidar_from_disparity

    rng = np.random.default_rng(0)
    with layout.open_sequence_h5(folder) as h5:
        for i in range(frames):
            scene = procedural_scene(50 + i, *size)
            if i == 0:
                layout.write_calibration(h5, layout.calibration_from_K(scene["K"], scene["baseline"], size))
            images = {"rgb_left": scene["rgb_left"], "rgb_right": scene["rgb_right"],
                      "nir_left": scene["rgb_left"][..., 1:2], "nir_right": scene["rgb_right"][..., 1:2]}
            points = lidar_from_disparity(scene["disparity_left"], scene["K"], scene["baseline"], rng, 200)
            layout.write_frame(folder, h5, f"{i:06d}", images, lidar_points_m=points, attrs={"condition": "night"})
    return folder


def test_image_fusion_trains_on_captured_frames_as_an_option(tmp_path):
    real = _captured(tmp_path / "real")
    c = small("image_fusion")
    c.batch_size = 4
    c.data.mixed, c.data.first_epochs = [procedural_source(num_scenes=2, height=24, width=32), folder_source(str(real))], 0
    with pytest.raises(ValueError, match=r"^config\.data\.mixed\.1: .*image_fusion\.real_frames=True"):
        make_training_pipeline(c)
    c.image_fusion.real_frames = True
    it = iter(make_training_pipeline(c))
    rows = [(bool(b["real"][i]), bool(b["lidar"][i]), int(b["rgb_left_clean"][i].max()))
            for b in (next(it) for _ in range(3)) for i in range(4)]
    assert {r[0] for r in rows} == {True, False}  # both kinds drawn
    assert all(lidar and top == 0 for is_real, lidar, top in rows if is_real)  # zeros: no target, LiDAR loss
    assert all(not lidar and top > 0 for is_real, lidar, top in rows if not is_real)
    rc = recipe("image_fusion", "real_frames")
    assert rc.image_fusion.real_frames and rc.loss.lidar_weight == 0.02
    assert [s.root for s in rc.data.mixed] == ["data/sceneflow", "data/real"] and rc.data.first_epochs == 0
    assert not recipe("image_fusion").image_fusion.real_frames and not recipe("image_fusion").data.mixed


def _check(capsys, config: str) -> str:
    assert train_command().main(["train.py", f"--config={config}", "--workdir", "w", "--check"]) == 0
    return capsys.readouterr().out


def test_check_names_each_recipes_subsets_augmentations_and_loss_form(capsys, monkeypatch):
    monkeypatch.chdir(REPO_ROOT)
    ff = _check(capsys, "configs/feature_fusion.py")
    for phrase in ("SceneFlow subsets driving+flyingthings3d", "real frames: their LiDAR points, LiDAR loss",
                   "disparity shift of synthetic frames", "vertical crop-resize of SceneFlow driving frames",
                   "loss: disparity: L1 on dense ground truth, every prediction, weights 0.9^(n - i - 1)",
                   "loss: LiDAR: 0.02 x depth L1 (fx B / d) in a 11 x 11 box around at most 5000 points per frame, "
                   "the last prediction",
                   "loss: photometric warp: 1 x (1 L1 + 1 DSSIM) of the RGB pair warped by the last prediction "
                   "(paper rule), real frames only"):
        assert phrase in ff, (phrase, ff)
    release = _check(capsys, "configs/feature_fusion.py:release_mix,pseudo_gt")
    assert "SceneFlow subsets driving;" in release and "SceneFlow subsets flyingthings3d;" in release
    assert "real frames: BPNet pseudo ground truth, sequence loss" in release
    hsv = _check(capsys, "configs/image_fusion.py")
    for phrase in ("SceneFlow subsets driving+flyingthings3d", "the clean RGB with the inputs",
                   "loss: image: 1 x (0.85 L1 + 0.15 DSSIM) of the fused image to the clean RGB, the left view",
                   "loss: disparity: 1 x L1 through the frozen RAFT-Stereo, the last prediction"):
        assert phrase in hsv, (phrase, hsv)
    assert "vertical crop-resize" not in hsv
    hsv_release = _check(capsys, "configs/image_fusion.py:release_loss")
    assert "loss: image: 150 x (0.15 L1 + 0.85 DSSIM)" in hsv_release
    assert "through the frozen RAFT-Stereo, every prediction, weights 0.9^(n - i - 1)" in hsv_release
    raft = _check(capsys, "configs/raft_stereo.py")
    assert "SceneFlow subsets driving+flyingthings3d" in raft and "weights 0.9^(15 (n - i - 1) / (n - 1))" in raft
