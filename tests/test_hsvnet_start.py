"""HSVNet started as the paper starts it: the encoder from a RAFT-Stereo checkpoint's `fnet` (in the paper's
instance-norm encoder it computes fnet's features), the rest fresh."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rgbnir_jax
from rgbnir_jax.checkpoint import path_names, save_variables, torch_key, variables_to_state_dict
from rgbnir_jax.inference.loading import fnet_keys_for_hsvnet, hsvnet_from_raft_stereo
from rgbnir_jax.models.config import HSVNetConfig
from rgbnir_jax.models.hsvnet import HSVNet
from rgbnir_jax.models.raft_stereo import RAFTStereo, normalize_image
from rgbnir_jax.training.config import base_config, validate
from rgbnir_jax.training.tasks import hsvnet_start
from train_helpers import load_config

# n_downsample 2 as the released checkpoints (HSVNet's strides); the rest small
SMALL = rgbnir_jax.RAFTStereoConfig(hidden_dims=(16, 16, 16), n_downsample=2, n_gru_layers=1, corr_levels=2,
                                    corr_radius=2)


@pytest.fixture(scope="module")
def raft_state():
    """A RAFT-Stereo state dict with random weights, under the released files' `module.` keys."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rgbnir_jax.RandomWeightsWarning)
        model = rgbnir_jax.load_stereo_model(None, SMALL, seed=7)
    return {f"module.{k}": v for k, v in variables_to_state_dict(model.variables).items()}


def _by_key(variables):
    leaves = jax.tree_util.tree_flatten_with_path(variables)[0]
    return {torch_key(path_names(p)): np.asarray(v) for p, v in leaves}


def _as_torch_layout(value):
    return value.transpose(3, 2, 0, 1) if value.ndim == 4 else value  # HWIO -> OIHW


def _hsv_shapes(config):
    leaves = jax.tree_util.tree_flatten_with_path(rgbnir_jax.inference.variable_shapes("image_fusion", config))[0]
    return {torch_key(path_names(p)): v.shape for p, v in leaves}


def test_the_encoder_convolutions_are_fnets_names_and_shapes(raft_state):
    mapping = fnet_keys_for_hsvnet()
    assert len(mapping) == 32  # 16 convolutions: weight and bias
    assert mapping["encoder.conv1.weight"] == "fnet.conv1.weight"
    assert mapping["encoder.layer3.0.downsample.0.bias"] == "fnet.layer3.0.downsample.0.bias"
    assert not any(".norm" in k for k in mapping)  # fnet's instance norms have no parameters
    assert not any(".norm" in k for k in raft_state if k.startswith("module.fnet."))
    hsv = _hsv_shapes(HSVNetConfig())
    # the paper's instance-norm encoder holds exactly fnet's tensors: all of them are copied
    assert set(mapping) == {k for k in hsv if k.startswith("encoder.")}
    assert set(mapping.values()) == {k[len("module."):] for k in raft_state if k.startswith("module.fnet.")}
    for ours, theirs in mapping.items():
        assert _as_torch_layout(np.empty(hsv[ours])).shape == raft_state["module." + theirs].shape, ours
    batch = _hsv_shapes(HSVNetConfig(encoder_norm="batch"))  # the release's class: 15 batch norms x 4 more
    assert fnet_keys_for_hsvnet(HSVNetConfig(encoder_norm="batch")) == mapping
    assert len([k for k in batch if k.startswith("encoder.")]) == 32 + 4 * 15


def _features(raft_state, config, image):
    """(fnet's, the started HSVNet encoder's) features of one normalised image, float32 numpy."""
    raft = {"params": jax.tree_util.tree_map(jnp.asarray, rgbnir_jax.load_stereo_model(
        {k[len("module."):]: v for k, v in raft_state.items()}, SMALL).variables["params"])}
    fnet = RAFTStereo(SMALL).apply(raft, image, method=lambda m, x: m.fnet(x))
    hsv_variables = hsvnet_from_raft_stereo(raft_state, seed=5, config=config)[0]
    ours = HSVNet(config).apply(hsv_variables, image, method=HSVNet.features)
    return np.asarray(fnet, np.float32), np.asarray(ours, np.float32)


def test_the_started_encoder_computes_fnets_features(raft_state):
    rng = np.random.default_rng(11)
    image = normalize_image(jnp.asarray(rng.uniform(0, 255, (2, 32, 48, 3)), jnp.float32))  # as both models do
    fnet, ours = _features(raft_state, HSVNetConfig(encoder_norm="instance"), image)
    assert fnet.shape == ours.shape == (2, 8, 12, 256) and fnet.dtype == ours.dtype == np.float32
    assert np.abs(fnet).max() > 1e-2  # not a trivially zero comparison
    assert np.linalg.norm(ours - fnet) <= 1e-5 * np.linalg.norm(fnet)
    # the release's batch-norm class with fnet's convolutions and fresh (identity) batch norms does not
    _, batch = _features(raft_state, HSVNetConfig(encoder_norm="batch"), image)
    cosine = np.sum(batch * fnet) / (np.linalg.norm(batch) * np.linalg.norm(fnet))
    assert cosine < 0.9, cosine


@pytest.mark.parametrize("kind", ["pth", "npz", "dict"])
def test_loaded_encoder_equals_the_raft_checkpoints_fnet(raft_state, tmp_path, kind):
    if kind == "pth":
        torch = pytest.importorskip("torch", reason="reading .pth needs torch (the .[torch] extra)")
        source = tmp_path / "raft.pth"
        torch.save({k: torch.from_numpy(np.array(v)) for k, v in raft_state.items()}, source)
    elif kind == "npz":
        source = tmp_path / "raft.npz"
        np.savez(source, **{k[len("module."):]: v for k, v in raft_state.items()})
    else:
        source = raft_state
    got = _by_key(rgbnir_jax.load_image_fusion_model(source, seed=3).variables)
    fresh = _by_key(hsvnet_from_raft_stereo(raft_state, seed=3)[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rgbnir_jax.RandomWeightsWarning)
        random = _by_key(rgbnir_jax.load_image_fusion_model(None, seed=3).variables)
    mapping = fnet_keys_for_hsvnet()
    for ours, theirs in mapping.items():
        np.testing.assert_array_equal(_as_torch_layout(got[ours]), np.asarray(raft_state["module." + theirs]),
                                      err_msg=ours)
    others = [k for k in got if k not in mapping]
    assert any(k.startswith("fusion.") for k in others) and any(k.startswith("channel_reduction.") for k in others)
    assert not any(k.startswith("encoder.") for k in others)  # the instance-norm encoder is fnet, whole
    for key in others:  # everything else: the fresh initialisation of the seed
        np.testing.assert_array_equal(got[key], random[key], err_msg=key)
        np.testing.assert_array_equal(got[key], fresh[key], err_msg=key)


def test_the_release_class_start_keeps_fresh_batch_norms(raft_state):
    batch = HSVNetConfig(encoder_norm="batch")
    model = rgbnir_jax.load_image_fusion_model(raft_state, config=batch)
    got = _by_key(model.variables)
    assert model.config == batch
    np.testing.assert_array_equal(_as_torch_layout(got["encoder.conv1.weight"]),
                                  raft_state["module.fnet.conv1.weight"])
    assert np.all(got["encoder.norm1.running_var"] == 1) and np.all(got["encoder.norm1.running_mean"] == 0)
    assert np.all(got["encoder.layer2.0.norm3.weight"] == 1) and np.all(got["encoder.layer2.0.norm3.bias"] == 0)


def test_the_encoder_norm_is_picked_from_the_file_and_saved(raft_state, tmp_path):
    started = rgbnir_jax.load_image_fusion_model(raft_state)  # a RAFT-Stereo start: the paper's encoder
    assert started.config == HSVNetConfig(encoder_norm="instance")
    started.save(tmp_path / "started.npz")
    back = rgbnir_jax.load_image_fusion_model(tmp_path / "started.npz")
    assert back.config.encoder_norm == "instance"
    assert not any(".norm" in k for k in _by_key(back.variables) if k.startswith("encoder."))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rgbnir_jax.RandomWeightsWarning)
        release_class = rgbnir_jax.load_image_fusion_model(None, config=HSVNetConfig(encoder_norm="batch"))
    release_class.save(tmp_path / "batch.npz")
    assert rgbnir_jax.load_image_fusion_model(tmp_path / "batch.npz").config.encoder_norm == "batch"
    # a file saved before the field existed records no config: the batch-norm encoder it was trained with
    save_variables(tmp_path / "older.npz", release_class.variables, {"kind": "image_fusion", "config": None})
    assert rgbnir_jax.load_image_fusion_model(tmp_path / "older.npz").config.encoder_norm == "batch"
    # the state dict alone (no metadata): the batch norms' keys tell
    plain = variables_to_state_dict(release_class.variables)
    assert rgbnir_jax.load_image_fusion_model(plain).config.encoder_norm == "batch"
    with pytest.raises(ValueError, match="encoder_norm"):
        HSVNetConfig(encoder_norm="group")


def test_a_config_that_does_not_fit_the_variables_is_refused(raft_state):
    instance = rgbnir_jax.load_image_fusion_model(raft_state)
    rgb, nir = np.full((1, 32, 32, 3), 90.0, np.float32), np.full((1, 32, 32, 1), 60.0, np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rgbnir_jax.RandomWeightsWarning)
        batch = rgbnir_jax.load_image_fusion_model(None, config=HSVNetConfig(encoder_norm="batch")).variables
    with pytest.raises(ValueError, match="batch-norm encoder, the config says encoder_norm='instance'"):
        rgbnir_jax.make_image_fusion_fn(HSVNetConfig())(batch, rgb, nir)
    with pytest.raises(ValueError, match="instance-norm encoder, the config says encoder_norm='batch'"):
        rgbnir_jax.make_image_fusion_fn(HSVNetConfig(encoder_norm="batch"))(instance.variables, rgb, nir)
    fused = rgbnir_jax.make_image_fusion_fn()(instance.variables, rgb, nir)  # no config: the variables' own
    np.testing.assert_array_equal(np.asarray(fused), np.asarray(instance.fuse(rgb, nir)))


def test_a_checkpoint_without_fnet_is_refused(raft_state):
    no_fnet = {k: v for k, v in raft_state.items() if not k.startswith("module.fnet.")}
    with pytest.raises(ValueError, match="no RAFT-Stereo fnet"):
        hsvnet_from_raft_stereo(no_fnet)


def _image_fusion_config(tmp_path, raft_state, **section):
    path = tmp_path / "raft.npz"
    np.savez(path, **raft_state)
    c = base_config("image_fusion")
    c.image_fusion.stereo_checkpoint = str(path)
    c.image_fusion.update(section)
    c.frozen = (r"^stereo/", r"^fusion/encoder/")
    return c, path


def test_the_recipes_paper_start_takes_the_stereo_checkpoints_fnet(raft_state, tmp_path, capsys):
    c, _ = _image_fusion_config(tmp_path, raft_state, start="raft_fnet")
    validate(c)  # a frozen encoder needs no HSVNet checkpoint with this start
    assert c.image_fusion.encoder_norm == "instance"  # the schema's default: the paper's
    got = _by_key(hsvnet_start(c))
    np.testing.assert_array_equal(_as_torch_layout(got["encoder.layer2.0.conv1.weight"]),
                                  raft_state["module.fnet.layer2.0.conv1.weight"])
    assert "encoder.norm1.running_mean" not in got
    assert "encoder (instance norm)" in capsys.readouterr().err
    c.image_fusion.encoder_norm = "batch"  # the release's class
    got = _by_key(hsvnet_start(c))
    assert np.all(got["encoder.norm1.running_var"] == 1)
    assert "the encoder's batch norms" in capsys.readouterr().err
    c.image_fusion.start = "checkpoint"
    with pytest.raises(ValueError, match="init_checkpoint is empty"):
        validate(c)
    c.image_fusion.encoder_norm = "layer"
    with pytest.raises(ValueError, match="image_fusion.encoder_norm"):
        validate(c, check_paths=False)


def test_the_recipe_uses_the_papers_encoder_and_the_demos_their_weights():
    assert load_config("image_fusion").image_fusion.encoder_norm == "instance"
    assert load_config("ordering_image_fusion").image_fusion.encoder_norm == "instance"  # the next demo weights
    assert load_config("demo_image_fusion").image_fusion.encoder_norm == "batch"  # as the committed ones were trained


def test_a_checkpoint_start_must_have_the_configs_encoder(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rgbnir_jax.RandomWeightsWarning)
        rgbnir_jax.load_image_fusion_model(None, config=HSVNetConfig(encoder_norm="batch")).save(tmp_path / "b.npz")
    c = base_config("image_fusion")
    c.init_checkpoint = str(tmp_path / "b.npz")
    with pytest.raises(ValueError, match="holds a batch-norm encoder: set --config.image_fusion.encoder_norm=batch"):
        hsvnet_start(c)
    c.image_fusion.encoder_norm = "batch"
    assert "encoder" in hsvnet_start(c)["batch_stats"]


def test_the_paper_start_refuses_an_hsvnet(raft_state, tmp_path):
    c, _ = _image_fusion_config(tmp_path, raft_state, start="raft_fnet")
    hsv = tmp_path / "hsv.npz"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rgbnir_jax.RandomWeightsWarning)
        np.savez(hsv, **variables_to_state_dict(rgbnir_jax.load_image_fusion_model(None).variables))
    c.init_checkpoint = str(hsv)
    with pytest.raises(ValueError, match="not a RAFT-Stereo checkpoint"):
        hsvnet_start(c)
    c.image_fusion.start = "elsewhere"
    with pytest.raises(ValueError, match="image_fusion.start"):
        validate(c)


@pytest.mark.parametrize("written, want", [("instance", "instance"), ("batch", "batch"), (None, "batch")])
def test_extract_records_the_encoder_norm(raft_state, tmp_path, written, want):
    """A run's extracted HSVNet names its encoder; a config.json from before the key means the batch norms."""
    import json

    import orbax.checkpoint as ocp

    from rgbnir_jax.training.extract import extract

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rgbnir_jax.RandomWeightsWarning)
        fusion = rgbnir_jax.load_image_fusion_model(None, config=HSVNetConfig(encoder_norm=want)).variables
    c = base_config("image_fusion")
    if written is None:
        del c.image_fusion["encoder_norm"]
    else:
        c.image_fusion.encoder_norm = written
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text(json.dumps(c.to_dict()))
    state = {"params": {"fusion": fusion["params"], "stereo": {"x": np.zeros(2, np.float32)}},
             "model_state": {col: {"fusion": v} for col, v in fusion.items() if col != "params"}}
    manager = ocp.CheckpointManager((tmp_path / "run" / "checkpoints").absolute(), item_names=("state", "data"))
    manager.save(3, args=ocp.args.Composite(state=ocp.args.StandardSave(state)))
    manager.wait_until_finished()
    manager.close()
    out = extract(tmp_path / "run", tmp_path / "hsv.npz")
    loaded = rgbnir_jax.load_image_fusion_model(out)
    assert loaded.config.encoder_norm == want
    for a, b in zip(jax.tree_util.tree_leaves(loaded.variables), jax.tree_util.tree_leaves(fusion)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
