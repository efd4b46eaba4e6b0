"""The training losses and SSIM on cases with known answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgbnir_jax.training import losses
from rgbnir_jax.training.ssim import ssim
from rgbnir_jax.training.state import one_cycle_schedule, trainable_labels
from train_helpers import load_config as load_recipe


def test_sequence_weights_paper_and_raft_stereo_by_hand():
    """The paper's / the release's plain 0.9^(n - i - 1) against RAFT-Stereo's adjusted weighting."""
    paper14, raft14 = (np.asarray(losses.sequence_weights(14, weighting=w)) for w in ("paper", "raft_stereo"))
    np.testing.assert_allclose([paper14[0], raft14[0]], [0.9 ** 13, 0.9 ** 15], rtol=1e-6)  # 0.254 vs 0.206
    np.testing.assert_allclose(paper14[-1], 1.0)
    np.testing.assert_allclose(np.sum(losses.sequence_weights(22, weighting="paper")), (1 - 0.9 ** 22) / 0.1,
                               rtol=1e-5)  # 9.02
    g = 0.9 ** (15 / 21)
    np.testing.assert_allclose(np.sum(losses.sequence_weights(22)), (1 - g ** 22) / (1 - g), rtol=1e-5)  # 11.16
    with pytest.raises(ValueError, match="weighting"):
        losses.sequence_weights(3, weighting="adjusted")


def test_the_paper_recipes_use_the_papers_weighting():
    for name, want in (("feature_fusion", "paper"), ("image_fusion", "paper"), ("raft_stereo", "raft_stereo")):
        assert load_recipe(name).loss.weighting == want, name


def test_baselines_name_the_papers_own_citations():
    from rgbnir_jax.evaluation.baselines import EXTERNAL_BASELINES

    assert "Tian" in EXTERNAL_BASELINES["dpsnet"][1] and "ICCV 2023" in EXTERNAL_BASELINES["dpsnet"][1]
    assert "Guo" in EXTERNAL_BASELINES["cspd"][1] and "2023" in EXTERNAL_BASELINES["cspd"][1]


def test_sequence_weights_follow_the_reference_gamma():
    w = np.asarray(losses.sequence_weights(16, gamma=0.9))
    np.testing.assert_allclose(w, 0.9 ** np.arange(15, -1, -1), rtol=1e-6)
    w22 = np.asarray(losses.sequence_weights(22))
    np.testing.assert_allclose(w22[0], 0.9 ** 15, rtol=1e-5)  # the oldest always weighs gamma**15
    assert w22[-1] == 1.0


def test_sequence_loss_masks_invalid_and_large_disparities():
    target = jnp.array([[[1.0, 2.0, 800.0, jnp.nan]]])
    valid = jnp.array([[[True, True, True, True]]])
    preds = jnp.stack([target + 1.0, target + 3.0])
    preds = jnp.nan_to_num(preds)
    loss = losses.sequence_loss(preds, target, valid, gamma=0.9)
    g = 0.9 ** 15
    np.testing.assert_allclose(float(loss), g * 1.0 + 3.0, rtol=1e-6)
    m = losses.disparity_metrics(target[0:1] + jnp.array([0.5, 4.0, 0, 0]), target, valid)
    np.testing.assert_allclose([m["epe"], m["px1"], m["px3"], m["px5"]], [2.25, 0.5, 0.5, 1.0], rtol=1e-6)


_lidar_loss = jax.jit(losses.lidar_loss, static_argnames=("radius", "max_points"))


def test_lidar_loss_is_l1_of_depth_over_the_box():
    h, w, r = 20, 24, 2
    disp = jnp.full((1, h, w), 4.0)
    target = jnp.full((1, h, w), jnp.nan).at[0, 10, 12].set(5.0)
    valid = jnp.isfinite(target)
    fx, b = jnp.array([100.0]), jnp.array([0.1])
    loss = _lidar_loss(disp, target, valid, fx, b, radius=r, max_points=8)
    np.testing.assert_allclose(float(loss), abs(10 / 4 - 10 / 5), rtol=1e-6)
    # a point in the corner counts only the in-image part of its box; a wrong pixel inside it raises the loss
    target2 = target.at[0, 0, 0].set(4.0)
    disp2 = disp.at[0, 1, 1].set(2.0)
    loss2 = _lidar_loss(disp2, target2, jnp.isfinite(target2), fx, b, radius=r, max_points=8)
    expected = (25 * 0.5 + (8 * 0 + abs(5 - 2.5))) / (25 + 9)
    np.testing.assert_allclose(float(loss2), expected, rtol=1e-5)


def test_lidar_points_are_a_uniform_sample_that_covers_the_image():
    h, w, k = 64, 80, 256
    dense = jnp.ones((h, w), bool)  # a dense frame: the old raster-order pick kept only the top 4 rows
    idx, ok = jax.jit(losses.lidar_points, static_argnums=1)(dense, k, jax.random.key(3))
    idx = np.asarray(idx)
    assert idx.shape == (k,) and np.asarray(ok).all() and len(np.unique(idx)) == k
    rows, cols = idx // w, idx % w
    assert np.ptp(rows) > 0.9 * h and np.ptp(cols) > 0.9 * w
    bands = np.bincount(rows * 8 // h, minlength=8)  # 8 horizontal bands of the image, ~32 points each
    assert bands.min() >= 16 and bands.max() <= 48
    again, _ = losses.lidar_points(dense, k, jax.random.key(3))
    other, _ = losses.lidar_points(dense, k, jax.random.key(4))
    np.testing.assert_array_equal(np.asarray(again), idx)  # seeded
    assert set(np.asarray(other).tolist()) != set(idx.tolist())
    # fewer valid pixels than k: all of them, the rest of the fixed-shape output masked
    sparse = jnp.zeros((h, w), bool).at[5, 7].set(True).at[60, 70].set(True)
    idx, ok = losses.lidar_points(sparse, k, jax.random.key(0))
    assert int(ok.sum()) == 2 and set(np.asarray(idx)[np.asarray(ok)].tolist()) == {5 * w + 7, 60 * w + 70}


def test_lidar_loss_on_sampled_points_is_the_hand_computed_mean():
    # 3 LiDAR points, 2 kept: the loss is the box mean over exactly the sampled ones
    h, w, r = 6, 8, 1
    fx, b = jnp.array([10.0]), jnp.array([0.5])  # depth = 5 / d
    target = jnp.full((1, h, w), jnp.nan).at[0, 1, 1].set(1.0).at[0, 3, 4].set(2.0).at[0, 5, 7].set(5.0)
    disp = jnp.full((1, h, w), 2.5)  # depth 2 everywhere
    valid = jnp.isfinite(target)
    key = jax.random.key(7)
    loss = _lidar_loss(disp, target, valid, fx, b, radius=r, max_points=2, key=key)
    idx, ok = jax.jit(losses.lidar_points, static_argnums=1)(valid[0], 2, jax.random.split(key, 1)[0])
    per_point = {1 * w + 1: (9, 9 * abs(2 - 5.0)), 3 * w + 4: (9, 9 * abs(2 - 2.5)), 5 * w + 7: (4, 4 * abs(2 - 1.0))}
    chosen = [per_point[int(i)] for i in np.asarray(idx)[np.asarray(ok)]]
    assert len(chosen) == 2
    np.testing.assert_allclose(float(loss), sum(e for _, e in chosen) / sum(n for n, _ in chosen), rtol=1e-6)
    everything = _lidar_loss(disp, target, valid, fx, b, radius=r, max_points=8)
    np.testing.assert_allclose(float(everything), (27 + 4.5 + 4) / 22, rtol=1e-6)
    # the sequence loss scores every update on the same points
    preds = jnp.stack([disp, disp])
    seq = jax.jit(losses.lidar_sequence_loss, static_argnames=("radius", "max_points"))(
        preds, target, valid, fx, b, radius=r, max_points=2, key=key, gamma=0.9)
    np.testing.assert_allclose(float(seq), float(loss) * float(jnp.sum(losses.sequence_weights(2))), rtol=1e-6)


def test_warp_and_occlusion():
    rng = np.random.default_rng(0)
    right = jnp.asarray(rng.uniform(0, 255, (1, 4, 16, 3)), jnp.float32)
    disp = jnp.full((1, 4, 16), 3.0)
    warped = losses.warp_right_to_left(right, disp)
    np.testing.assert_allclose(warped[:, :, 3:], right[:, :, :13], rtol=1e-6)
    mask = losses.occlusion_mask(disp)
    assert not mask[0, 0, :3].any() and mask[0, 0, 3:].all()
    # a near object at x = 8..9 (disparity 6) hides background pixels x = 5..7 (they land at x_r = 2..4)
    d = disp.at[:, :, 8:10].set(6.0)
    mask = np.asarray(losses.occlusion_mask(d))[0, 0]
    assert mask[8:10].all() and not mask[5:8].any() and mask[3:5].all() and mask[10:].all()
    assert float(losses.photometric_warp_loss(disp, warped, right)) < 1e-6


def test_ssim_and_image_loss():
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.uniform(0, 255, (2, 16, 16, 3)), jnp.float32)
    np.testing.assert_allclose(ssim(x, x, data_range=255.0), 1.0, atol=1e-5)
    assert float(jnp.mean(ssim(x, 255.0 - x, data_range=255.0))) < 0.0
    assert float(losses.image_fusion_loss(x, x)) < 1e-6
    np.testing.assert_allclose(float(losses.image_fusion_loss(jnp.zeros_like(x), jnp.full_like(x, 255.0))),
                               0.85 + 0.15 * float(jnp.mean((1 - ssim(jnp.zeros_like(x), jnp.ones_like(x))) / 2)),
                               rtol=1e-5)


def test_losses_have_finite_gradients():
    disp = jnp.full((1, 8, 16), 2.0)
    img = jnp.asarray(np.random.default_rng(2).uniform(0, 255, (1, 8, 16, 3)), jnp.float32)
    g = jax.jit(jax.grad(lambda d: losses.photometric_warp_loss(d, img, img)))(disp)
    assert np.isfinite(np.asarray(g)).all() and np.abs(np.asarray(g)).sum() > 0


def test_one_cycle_and_labels():
    s = one_cycle_schedule(peak_value=2e-4, total_steps=1000)
    np.testing.assert_allclose([s(0), s(10), s(1000)], [2e-4 / 25, 2e-4, 2e-4 / 25e4], rtol=1e-5)
    params = {"fnet": {"conv1": {"kernel": 1}}, "fusion": {"conv": {"kernel": 1}}}
    labels = trainable_labels(params, frozen=[r"^fnet/"])
    assert labels == {"fnet": {"conv1": {"kernel": "frozen"}}, "fusion": {"conv": {"kernel": "trainable"}}}
    with pytest.raises(ValueError, match="matches no parameter"):
        trainable_labels(params, frozen=[r"^fnett/"])
    with pytest.raises(ValueError, match="nothing to train"):
        trainable_labels(params, frozen=[r"."])


def test_the_trainer_builds_the_pipeline_the_config_asks_for():
    """The release's disparity shift and Driving-only vertical crop-resize reach the feature-fusion recipe's
    pipeline, this project's own flip and jitter are off by default, and `describe_pipeline` (train.py --check)
    says so."""
    from rgbnir_jax.training.config import base_config
    from rgbnir_jax.training.data import pipeline_options
    from rgbnir_jax.training.describe import describe_pipeline

    assert pipeline_options(base_config("raft_stereo").data) == {"augment": False, "disparity_shift": False,
                                                                 "vertical_crop_resize": False, "color_augment": False}
    data = load_recipe("feature_fusion").data
    assert pipeline_options(data)["disparity_shift"] and not pipeline_options(data)["augment"]
    assert pipeline_options(data)["vertical_crop_resize"].subsets == ("driving",)
    steps = describe_pipeline(data)
    assert any("disparity shift" in s for s in steps) and not any("flip" in s for s in steps)
    assert steps.index(next(s for s in steps if "disparity shift" in s)) < steps.index(f"random crop {tuple(data.crop)}")


def _lidar_batch(h=6, w=8):
    """One frame supervised by one LiDAR point at (3, 4) of disparity 2.5 (depth fx B / d = 5 / 2.5 = 2 m)."""
    target = jnp.full((1, h, w), jnp.nan).at[0, 3, 4].set(2.5)
    return {"disparity": target, "valid": jnp.isfinite(target), "lidar": jnp.array([True]),
            "fx": jnp.array([10.0]), "baseline_m": jnp.array([0.5]), "real": jnp.array([True])}


def _loss_config(**loss):
    from rgbnir_jax.training.config import base_config

    cfg = base_config("feature_fusion")
    cfg.loss.update({"weighting": "paper", "lidar_weight": 0.5, "lidar_radius": 1, **loss})
    return cfg


def test_lidar_loss_scores_the_last_prediction_by_default_and_every_one_as_an_option():
    """Two predictions, constant maps: 5 px (depth 1 m, error 1 m) then 2 px (2.5 m, error 0.5 m).  The paper's
    L_lidar on d_n is 0.5 m; the sequence form 0.9 * 1 + 1 * 0.5 = 1.4 m.  The real frame has no dense ground
    truth, so the sequence term is 0 and the total is the LiDAR weight times that."""
    from rgbnir_jax.training.tasks import _supervised

    batch = _lidar_batch()
    preds = jnp.stack([jnp.full((1, 6, 8), 5.0), jnp.full((1, 6, 8), 2.0)])
    for form, expect in (("last", 0.5), ("sequence", 0.9 * 1.0 + 0.5)):
        cfg = _loss_config(lidar_predictions=form)
        loss, parts = _supervised(preds, batch, cfg, jax.random.key(0))
        np.testing.assert_allclose([float(parts["lidar_loss"]), float(loss)], [expect, 0.5 * expect], rtol=1e-6)
        assert float(parts["sequence_loss"]) == 0.0
    # the default is the paper's form
    assert _loss_config().loss.lidar_predictions == "last"


def test_lidar_points_cap_is_the_releases_5000():
    from rgbnir_jax.training.config import base_config

    assert losses.LIDAR_MAX_POINTS == 5000 == base_config("feature_fusion").loss.lidar_max_points
    assert load_recipe("feature_fusion").loss.lidar_max_points == 5000
    # 6000 valid pixels, at most 5000 scored
    idx, ok = losses.lidar_points(jnp.ones((60, 100), bool), losses.LIDAR_MAX_POINTS)
    assert idx.shape == (5000,) and bool(ok.all())


def test_the_image_fusion_disparity_term_on_one_map_or_the_sequence():
    """Target 3 px; predictions 4 then 3.5: the paper's L_gt on the predicted map is 0.5, the release's
    gt_loss 0.9 * 1 + 1 * 0.5 = 1.4."""
    from rgbnir_jax.training.tasks import _supervised

    b, h, w = 1, 4, 5
    batch = {"disparity": jnp.full((b, h, w), 3.0), "valid": jnp.ones((b, h, w), bool), "lidar": jnp.zeros(b, bool),
             "fx": jnp.ones(b), "baseline_m": jnp.ones(b), "real": jnp.zeros(b, bool)}
    preds = jnp.stack([jnp.full((b, h, w), 4.0), jnp.full((b, h, w), 3.5)])
    cfg = _loss_config(lidar_weight=0.0)
    for form, expect in (("last", 0.5), ("sequence", 1.4)):
        loss, _ = _supervised(preds, batch, cfg, None, dense_predictions=form)
        np.testing.assert_allclose(float(loss), expect, rtol=1e-6)
    loss, _ = _supervised(preds[-1:], batch, cfg, None, dense_predictions="last")  # one map in
    np.testing.assert_allclose(float(loss), 0.5, rtol=1e-6)


def test_the_image_fusion_recipe_balances_its_loss_as_the_paper_and_the_release_as_an_option():
    paper, release = load_recipe("image_fusion"), load_recipe("image_fusion", "release_loss")
    def pick(c):
        section = c.image_fusion
        return section.photometric, section.image_weight, section.disparity_weight, section.disparity_predictions

    assert pick(paper) == ("paper", 1.0, 1.0, "last")
    assert pick(release) == ("release", 150.0, 1.0, "sequence") and release.loss.weighting == "paper"
    assert losses.PHOTOMETRIC_RULES["paper"] == (0.85, 0.15) and losses.PHOTOMETRIC_RULES["release"] == (0.15, 0.85)


def test_the_feature_fusion_recipe_trains_real_frames_by_lidar_and_pseudo_ground_truth_is_an_option():
    ff = load_recipe("feature_fusion")
    real = [s for s in ff.data.mixed if s.root == "data/real"]
    assert [s.supervision for s in real] == ["lidar"] and ff.loss.lidar_weight == 0.02
    assert ff.loss.photometric_rule == "paper" and ff.loss.photometric_weight == 1.0
    assert losses.WARP_RULES == {"paper": (1.0, 1.0), "release": (0.15, 0.85), "l1_heavy": (0.85, 0.15)}
    for options in ("pseudo_gt", "release_mix,pseudo_gt"):
        assert [s.supervision for s in load_recipe("feature_fusion", options).data.mixed
                if s.root == "data/real"] == ["pseudo"]
    assert ff.num_steps == 500_000  # the release's arguments.py

