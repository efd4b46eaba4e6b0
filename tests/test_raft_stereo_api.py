"""The public RAFT-Stereo API: loading from every source, validation, padding, no recompilation."""

import os
import pathlib
import re
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rgbnir_jax
from tolerance import assert_close
from rgbnir_jax.checkpoint import CheckpointMismatchError, read_state_dict
from rgbnir_jax.checkpoint.convert import variables_to_state_dict
from rgbnir_jax.models.padding import pad_amounts

# A small configuration keeps compilation short; the encoders' widths are fixed by the architecture.
SMALL = rgbnir_jax.RAFTStereoConfig(hidden_dims=(32, 32, 32), n_downsample=3, n_gru_layers=2, valid_iters=2)


@pytest.fixture(scope="module")
def model():
    return rgbnir_jax.load_stereo_model(None, SMALL, seed=1)


def images(n=1, h=64, w=96, seed=0):
    rng = np.random.default_rng(seed)
    left = rng.integers(0, 256, (n, h, w, 3)).astype(np.uint8)
    return left, np.roll(left, -2, axis=2)


def test_output_shape_dtype_and_unbatched_input(model):
    left, right = images()
    out = model.disparity(left, right)
    assert out.shape == (1, 64, 96) and out.dtype == jnp.float32
    np.testing.assert_allclose(model.disparity(left[0], right[0]), out, atol=1e-5)
    np.testing.assert_allclose(model.disparity(left.astype(np.float32), right.astype(np.float32)), out, atol=1e-5)
    predictions = model.predictions(left, right, 2)
    assert predictions.shape == (2, 1, 64, 96)
    np.testing.assert_allclose(predictions[-1], out, atol=1e-5)


def test_padding_split_evenly_with_edge_replication(model):
    assert pad_amounts(100, 157) == ((14, 14), (1, 2))
    assert pad_amounts(128, 160) == ((0, 0), (0, 0))
    left, right = images(h=50, w=75)
    (top, bottom), (lft, rgt) = pad_amounts(50, 75)
    pad = lambda x: np.pad(x, ((0, 0), (top, bottom), (lft, rgt), (0, 0)), mode="edge")
    padded = np.asarray(model.disparity(pad(left), pad(right)))
    np.testing.assert_allclose(model.disparity(left, right), padded[:, top:top + 50, lft:lft + 75], atol=1e-5)


def test_batch_items_are_independent(model):
    left, right = images(n=2, seed=3)
    both = np.asarray(model.disparity(left, right, iters=2))
    one = np.asarray(model.disparity(left[1:], right[1:], iters=2))[0]
    assert_close(both[1], one, floor=1e-4)


def test_repeated_shape_does_not_recompile(model):
    model.disparity(*images(seed=5), iters=2)
    fn = rgbnir_jax.make_disparity_fn(model.config, 2)  # the model's own program: one shared cache
    before = fn._cache_size()
    for seed in range(3):
        left, right = images(seed=seed)
        model.disparity(left, right, iters=2)
        model.disparity(left.astype(np.float32)[0], right.astype(np.float32)[0], iters=2)
    assert fn._cache_size() == before


def test_make_disparity_fn_matches_model(model):
    fn = rgbnir_jax.make_disparity_fn(SMALL, 2)
    left, right = images(seed=7)
    expected = model.disparity(left, right, 2)
    np.testing.assert_allclose(fn(model.variables, left.astype(np.float32), right.astype(np.float32)),
                               expected, atol=1e-5)


def test_make_disparity_fn_takes_unbatched_images_as_the_model_does(model):
    fn = rgbnir_jax.make_disparity_fn(model.config, 2)
    left, right = images(seed=7)
    out = fn(model.variables, left[0], right[0])  # (H, W, 3) uint8, as model.disparity accepts
    assert out.shape == (1, 64, 96)
    np.testing.assert_allclose(out, model.disparity(left, right, 2), atol=1e-5)
    warm = fn(model.variables, left[0], right[0], init=np.ones((64, 96), np.float32))
    np.testing.assert_allclose(warm, model.disparity(left, right, 2, init=np.ones((64, 96))), atol=1e-5)


def test_make_disparity_fn_with_another_configs_variables_is_one_line_naming_the_config(model):
    fn = rgbnir_jax.make_disparity_fn(rgbnir_jax.RAFTStereoConfig(), 2)  # not the model's architecture
    left, right = images()
    with pytest.raises(ValueError) as error:
        fn(model.variables, left, right)
    message = str(error.value)
    assert "\n" not in message and "RAFTStereoConfig" in message and "model.config" in message, message
    assert re.search(r"\w+/\S+ has shape \(.*\), the config expects \(", message), message


@pytest.mark.parametrize("left, right, message", [
    (np.zeros((2, 2, 32, 32, 3)), np.zeros((2, 2, 32, 32, 3)), "shape"),
    (np.zeros((32, 32)), np.zeros((32, 32)), "shape"),
    (np.zeros((32, 32, 4)), np.zeros((32, 32, 4)), "channels"),
    (np.zeros((32, 32, 3)), np.zeros((32, 40, 3)), "same shape"),
    (np.zeros((0, 32, 3)), np.zeros((0, 32, 3)), "empty"),
    (np.full((32, 32, 3), np.nan), np.zeros((32, 32, 3)), "non-finite"),
    (np.full((32, 32, 3), 300.0), np.zeros((32, 32, 3)), "0..255"),
    (np.full((32, 32, 3), -1.0), np.zeros((32, 32, 3)), "0..255"),
    (np.zeros((32, 32, 3), bool), np.zeros((32, 32, 3), bool), "dtype"),
    ("left.png", np.zeros((32, 32, 3)), "left"),
])
def test_bad_input_raises_before_tracing(model, left, right, message):
    with pytest.raises(ValueError, match=message):
        model.disparity(left, right, iters=2)


@pytest.mark.parametrize("iters", [0, -1, 1.5, True])
def test_bad_iters(model, iters):
    left, right = images()
    with pytest.raises(ValueError, match="iters"):
        model.disparity(left, right, iters=iters)


def test_bad_input_never_traces():
    config = SMALL.replace(valid_iters=3)  # a configuration no other test runs
    fresh = rgbnir_jax.StereoModel(config, rgbnir_jax.load_stereo_model(None, SMALL).variables)
    with pytest.raises(ValueError):
        fresh.disparity(np.zeros((32, 32, 3)), np.zeros((32, 48, 3)), iters=2)
    assert rgbnir_jax.make_disparity_fn(config, 2)._cache_size() == 0


def test_bad_compute_dtype():
    with pytest.raises(ValueError, match="compute_dtype"):
        rgbnir_jax.load_stereo_model(None, SMALL, compute_dtype="float16")


def test_sources_round_trip(model, tmp_path):
    state = variables_to_state_dict(model.variables)
    left, right = images(seed=11)
    expected = np.asarray(model.disparity(left, right))
    prefixed = {"module." + k: v for k, v in state.items()}
    np.savez(tmp_path / "w.npz", **state)
    from safetensors.numpy import save_file
    save_file({k: np.ascontiguousarray(v) for k, v in state.items()}, str(tmp_path / "w.safetensors"))
    for source in (state, prefixed, tmp_path / "w.npz", str(tmp_path / "w.safetensors")):
        loaded = rgbnir_jax.load_stereo_model(source, SMALL)
        np.testing.assert_array_equal(loaded.disparity(left, right), expected)


def test_orbax_round_trip_is_exact(model, tmp_path):
    model.save(tmp_path / "ckpt")
    restored = rgbnir_jax.load_stereo_model(tmp_path / "ckpt", SMALL)
    for a, b in zip(jax.tree_util.tree_leaves(model.variables), jax.tree_util.tree_leaves(restored.variables)):
        np.testing.assert_array_equal(a, b)


def test_pth_checkpoint(model, tmp_path):
    torch = pytest.importorskip("torch", reason="the torch extra is not installed")
    state = {"module." + k: torch.from_numpy(np.ascontiguousarray(v))
             for k, v in variables_to_state_dict(model.variables).items()}
    torch.save(state, tmp_path / "w.pth")
    loaded = rgbnir_jax.load_stereo_model(tmp_path / "w.pth", SMALL)
    left, right = images()
    np.testing.assert_array_equal(loaded.disparity(left, right), model.disparity(left, right))
    torch.save({"model_state_dict": state, "epoch": 3}, tmp_path / "wrapped.pth")
    assert set(read_state_dict(tmp_path / "wrapped.pth")) == set(state)


def test_pth_without_torch_says_which_extra(monkeypatch, tmp_path):
    (tmp_path / "w.pth").write_bytes(b"not really")
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(ImportError, match=r"rgbnir-jax\[torch\]"):
        read_state_dict(tmp_path / "w.pth")


def test_checkpoint_of_another_architecture_lists_keys(model):
    state = variables_to_state_dict(model.variables)
    with pytest.raises(CheckpointMismatchError, match="mismatched") as info:
        rgbnir_jax.load_stereo_model(state, rgbnir_jax.RAFTStereoConfig())  # 128-wide GRUs expected
    message = str(info.value)  # counts, the first few keys, and what the checkpoint looks like
    assert re.search(r"\d+ mismatched \(\S+: shape", message) and "looks like RAFT-Stereo" in message
    assert len(message) < 1500
    with pytest.raises(CheckpointMismatchError, match="unexpected.*extra.weight"):
        rgbnir_jax.load_stereo_model({**state, "extra.weight": np.zeros(3)}, SMALL)
    missing = dict(state)
    del missing["fnet.conv1.weight"]
    with pytest.raises(CheckpointMismatchError, match="missing.*fnet.conv1.weight"):
        rgbnir_jax.load_stereo_model(missing, SMALL)


def test_unused_coarse_levels_are_accounted_for(model):
    # The reference saves the 1/32 GRU and heads even when n_gru_layers == 2 (like raftstereo-realtime.pth).
    state = variables_to_state_dict(model.variables)
    full = variables_to_state_dict(rgbnir_jax.load_stereo_model(None, SMALL.replace(n_gru_layers=3)).variables)
    extra = {k: v for k, v in full.items() if k.startswith(("cnet.layer5.", "cnet.outputs32.", "update_block.gru32."))}
    assert extra
    rgbnir_jax.load_stereo_model({**state, **extra}, SMALL)


def test_missing_checkpoint_file():
    with pytest.raises(FileNotFoundError, match="nowhere.pth"):
        rgbnir_jax.load_stereo_model("nowhere.pth")
    with pytest.raises(ValueError, match="unknown format"):
        read_state_dict(pathlib.Path(__file__))


def test_config_from_reference_args():
    args = {"hidden_dims": [128, 128, 128], "n_downsample": 3, "n_gru_layers": 2, "shared_backbone": True,
            "slow_fast_gru": True, "corr_levels": 4, "corr_radius": 4, "context_norm": "batch",
            "restore_ckpt": "x.pth", "mixed_precision": True, "valid_iters": 7}
    assert rgbnir_jax.RAFTStereoConfig.from_reference_args(args) == rgbnir_jax.RAFTStereoConfig.realtime()
    import argparse
    assert rgbnir_jax.RAFTStereoConfig.from_reference_args(argparse.Namespace(**args)).n_downsample == 3
    default = rgbnir_jax.RAFTStereoConfig()
    assert (default.hidden_dims, default.n_downsample, default.n_gru_layers, default.context_norm,
            default.valid_iters) == ((128, 128, 128), 2, 3, "batch", 32)
    with pytest.raises(ValueError, match="context_norm"):
        rgbnir_jax.RAFTStereoConfig(context_norm="layer")
    with pytest.raises(ValueError, match="n_gru_layers"):
        rgbnir_jax.RAFTStereoConfig(n_gru_layers=4)
