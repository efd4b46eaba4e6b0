"""The RGB-NIR feature-fusion stereo model: parity with the release on every GRU update, key sets,
schedules, batch (in)dependence, any size, starting from RAFT-Stereo, configuration."""

import numpy as np
import pytest

from conftest import fixture_state_dict, load_fixture, nchw_to_nhwc
from rgbnir_jax.checkpoint import CheckpointMismatchError
from rgbnir_jax import FeatureFusionConfig
from rgbnir_jax import load_feature_fusion_model
from rgbnir_jax.inference import from_raft_stereo, guess_feature_fusion_config
from tolerance import DISPARITY_PX, assert_close, assert_disparity_close


@pytest.fixture(scope="module")
def fixture():
    return load_fixture("feature_fusion_bAFF_nir")


@pytest.fixture(scope="module")
def state(fixture):
    return fixture_state_dict(fixture)


@pytest.fixture(scope="module")
def model(state):
    return load_feature_fusion_model(state)


@pytest.fixture(scope="module")
def inputs(fixture):
    rgb_l, rgb_r = nchw_to_nhwc(fixture["rgb_left"]), nchw_to_nhwc(fixture["rgb_right"])
    return rgb_l, rgb_r, fixture["nir_left"][:, 0], nchw_to_nhwc(fixture["nir_right"])


def _crop(inputs, h, w, y=0, x=0):
    return [a[:, y:y + h, x:x + w] for a in inputs]


def test_every_gru_update_matches_the_release(model, fixture, inputs):
    meta_iters = 4
    preds = np.asarray(model.predictions(*inputs, iters=meta_iters))
    expect = -fixture["flow_predictions"][:, :, 0]  # disparity = -flow
    assert preds.shape == expect.shape == (8, 1, 128, 160)
    errors = np.abs(preds - expect).reshape(8, -1).max(axis=1)
    assert errors.max() <= DISPARITY_PX, errors
    last = np.asarray(model.disparity(*inputs, iters=meta_iters))
    assert_disparity_close(last, -fixture["flow_up_test_mode"][:, 0])


def test_released_key_set_loads_exactly(state):
    assert guess_feature_fusion_config(state) == FeatureFusionConfig()
    with pytest.raises(CheckpointMismatchError, match="unexpected.*conv_pyramid.2.weight"):
        load_feature_fusion_model(dict(state, **{"conv_pyramid.2.weight": np.zeros(1, np.float32)}))
    with pytest.raises(CheckpointMismatchError, match="missing.*fusion.attention_nir.global_attention"):
        load_feature_fusion_model({k: v for k, v in state.items() if "attention_nir.global" not in k})
    separate = dict(state, **{"fnet_nir." + k[5:]: v for k, v in state.items() if k.startswith("fnet.")})
    assert guess_feature_fusion_config(separate).shared_fusion is False


def test_schedules_run_their_volumes_in_order(state, fixture, inputs):
    # The release's updates for "Nir" are fused, NIR, fused, NIR, ...: "Mixed" (fused, NIR, RGB) must start
    # with the same two updates.
    expect = -fixture["flow_predictions"][:, :, 0]
    mixed = FeatureFusionConfig.from_reference_args({"alter_option": "Mixed", "fusion": "bAFF"})
    preds = np.asarray(load_feature_fusion_model(state, mixed).predictions(*inputs, iters=1))
    assert preds.shape == (3, 1, 128, 160)
    assert_disparity_close(preds[:2], expect[:2])
    assert np.abs(preds[2] - preds[1]).max() > 1e-4  # the RGB update moved the match again


def test_per_sample_mode_is_batch_independent_at_any_size(state, inputs):
    # Two stereo pairs in one batch, at a size that needs padding (60 x 70 -> 64 x 96); changing the first
    # pair must not change the second's result in the per-sample mode (one compilation: same shapes).
    a, b = _crop(inputs, 60, 70, 0, 0), _crop(inputs, 60, 70, 50, 80)
    c = [np.ascontiguousarray(x[:, ::-1]) for x in a]  # another scene (flipped upside down)
    batch_ab = [np.concatenate([x, y]) for x, y in zip(a, b)]
    batch_cb = [np.concatenate([x, y]) for x, y in zip(c, b)]
    per_sample = load_feature_fusion_model(state, fusion_stats="sample")
    ab = np.asarray(per_sample.disparity(*batch_ab, iters=2))
    cb = np.asarray(per_sample.disparity(*batch_cb, iters=2))
    assert ab.shape == (2, 60, 70)
    assert_close(ab[1], cb[1], floor=1e-4)
    assert np.abs(ab[0] - cb[0]).max() > 1e-2


def test_start_from_raft_stereo():
    raft = fixture_state_dict(load_fixture("raft_stereo_standard"))
    config = FeatureFusionConfig()
    variables, copied = from_raft_stereo(raft, config)
    assert any(k.startswith("fnet.") for k in copied) and any(k.startswith("update_block.") for k in copied)
    assert not any(k.startswith(("fusion.", "conv_pyramid.")) for k in copied)
    kernel = variables["params"]["update_block"]["gru08"]["convq"]["kernel"]
    np.testing.assert_array_equal(np.asarray(kernel), raft["module.update_block.gru08.convq.weight"].transpose(2, 3, 1, 0))
    assert "fusion" in variables["params"] and "conv_pyramid" in variables["params"]


@pytest.mark.parametrize("kind", ["orbax", "npz"])
def test_start_from_every_kind_of_raft_stereo_source(tmp_path, kind):
    """A RAFT-Stereo checkpoint that `StereoModel.save` wrote (orbax directory or .npz) starts the fusion model."""
    import rgbnir_jax

    stereo = rgbnir_jax.load_stereo_model(None, seed=3)
    path = tmp_path / ("raft" if kind == "orbax" else "raft.npz")
    stereo.save(path)
    fusion = load_feature_fusion_model(path)
    got = fusion.variables["params"]["update_block"]["gru08"]["convq"]["kernel"]
    np.testing.assert_array_equal(np.asarray(got), np.asarray(stereo.variables["params"]["update_block"]["gru08"]
                                                                   ["convq"]["kernel"]))


def test_config_and_validation(model, inputs):
    cfg = FeatureFusionConfig.from_reference_args({"alter_option": "Origin", "fusion": "concat", "lr": 1e-4})
    assert cfg.schedule == ("nir", "rgb") and cfg.fusion == "ConCat" and cfg.volumes == ("nir", "rgb")
    with pytest.raises(ValueError, match="alter_option"):
        FeatureFusionConfig.from_reference_args({"alter_option": "Both"})
    with pytest.raises(ValueError, match="schedule"):
        FeatureFusionConfig(schedule=("fusion", "depth"))
    with pytest.raises(ValueError, match="shared_backbone"):
        FeatureFusionConfig(shared_backbone=True)
    rgb_l, rgb_r, nir_l, nir_r = inputs
    with pytest.raises(ValueError, match="nir_left"):
        model.disparity(rgb_l, rgb_r, nir_l[:, :50], nir_r)
    with pytest.raises(ValueError, match="rgb_right"):
        model.disparity(rgb_l, rgb_r * 3, nir_l, nir_r)
    with pytest.raises(ValueError, match="iters"):
        model.disparity(rgb_l, rgb_r, nir_l, nir_r, iters=0)


def _remats(jaxpr) -> int:
    text = str(jaxpr)
    return text.count("remat") + text.count("checkpoint[")


def test_the_gradient_recomputes_the_fusion(monkeypatch):
    """`encode` calls the fusion through `_fuse_recomputed`: the gradient's program has one more remat."""
    import jax
    import jax.numpy as jnp

    from rgbnir_jax.models import feature_fusion as ff

    config = FeatureFusionConfig(hidden_dims=(32, 32, 32), n_gru_layers=1, schedule=("fusion",), corr_levels=2)
    module = ff.RAFTStereoFusion(config, train=True)
    images = [jnp.zeros((1, 32, 64, c), jnp.float32) for c in (3, 3, 1, 1)]
    variables = jax.eval_shape(module.init, jax.random.PRNGKey(0), *images)

    def remats():  # a new function each time: JAX caches traces per function
        def loss(params, batch_stats):
            flow, updates = module.apply({"params": params, "batch_stats": batch_stats}, *images,
                                         mutable=["batch_stats"])
            return jnp.mean(flow ** 2), updates
        grad = jax.grad(loss, has_aux=True)
        return _remats(jax.make_jaxpr(grad)(variables["params"], variables["batch_stats"]))

    recomputed = remats()
    monkeypatch.setattr(ff, "_fuse_recomputed", ff._fuse)
    assert remats() == recomputed - 1


def test_recomputed_fusion_has_the_same_gradients_and_statistics():
    """The rematerialised fusion (bAFF, batch statistics, both views in one batch) gives the gradients and
    batch-norm statistics of the plain call."""
    import flax.linen as nn
    import jax
    import jax.numpy as jnp

    from rgbnir_jax.models import feature_fusion as ff
    from rgbnir_jax.models.attention import make_fusion

    class Fuse(nn.Module):
        recompute: bool

        @nn.compact
        def __call__(self, rgb, nir):
            fusion = make_fusion("bAFF", 64, views=2, module_name="fusion")
            return (ff._fuse_recomputed if self.recompute else ff._fuse)(fusion, rgb, nir)

    rng = np.random.default_rng(1)
    rgb, nir = (jnp.asarray(rng.standard_normal((2, 8, 12, 64)), jnp.float32) for _ in range(2))
    variables = Fuse(False).init(jax.random.PRNGKey(0), rgb, nir)

    def grads(recompute):
        def loss(params, rgb, nir):
            out, updates = Fuse(recompute).apply({**variables, "params": params}, rgb, nir, mutable=["batch_stats"])
            return jnp.sum(jnp.sin(out)), updates
        return jax.jit(jax.grad(loss, argnums=(0, 1, 2), has_aux=True))(variables["params"], rgb, nir)

    ours, theirs = (jax.tree_util.tree_leaves(grads(r)) for r in (True, False))
    assert len(ours) == len(theirs) > 10
    scale = max(float(np.abs(np.asarray(b)).max()) for b in theirs)
    for a, b in zip(ours, theirs):  # up to float32 rounding (biases before a batch norm: zero plus rounding)
        assert_close(a, b, floor=1e-6 * scale)


def test_xla_kernels_match_the_release_too(state, fixture, inputs):
    xla = load_feature_fusion_model(state, kernels="xla")
    assert_disparity_close(xla.disparity(*inputs, iters=4), -fixture["flow_up_test_mode"][:, 0])
