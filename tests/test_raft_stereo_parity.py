"""RAFT-Stereo against the PyTorch reference's golden tensors (`fixtures/raft_stereo_standard.npz`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rgbnir_jax
from rgbnir_jax.models.raft_stereo import RAFTStereo
from conftest import fixture_state_dict, load_fixture, nchw_to_nhwc
from tolerance import DISPARITY_PX, assert_close, assert_disparity_close


@pytest.fixture(scope="module")
def reference():
    fixture = load_fixture("raft_stereo_standard")
    model = rgbnir_jax.load_stereo_model(fixture_state_dict(fixture))
    return fixture, model, nchw_to_nhwc(fixture["image1"]), nchw_to_nhwc(fixture["image2"])


def test_state_dict_keys_all_accounted_for(reference):
    fixture, _, _, _ = reference
    from rgbnir_jax.checkpoint.convert import state_dict_to_variables
    from rgbnir_jax.inference import variable_shapes

    state = fixture_state_dict(fixture)
    assert all(k.startswith("module.") for k in state)
    _, report = state_dict_to_variables(state, variable_shapes("raft_stereo", rgbnir_jax.RAFTStereoConfig()))
    assert len(report.loaded) + len(report.aliases) + len(report.counters) == len(state)
    assert report.aliases and all(".downsample.1." in k for k in report.aliases)
    assert not report.ignored


ENCODER_OUTPUTS = ("fmap1", "fmap2", *(f"cnet_out{i}_{part}" for i in range(3) for part in ("net", "inp")))


@pytest.fixture(scope="module")
def encoders(reference):
    """The jitted feature and context encoders: variables -> the fixture's encoder outputs by name (NHWC)."""
    _, model, image1, image2 = reference
    module = RAFTStereo(model.config)

    @jax.jit
    def run(variables):
        fmap1, fmap2 = module.apply(variables, image1, image2, method=RAFTStereo.encode).fmaps["image"]
        levels = module.apply(variables, 2 * (jnp.asarray(image1) / 255.0) - 1, method=lambda m, x: m.cnet(x))
        out = {"fmap1": fmap1, "fmap2": fmap2}
        for i, (net, inp) in enumerate(levels):
            out[f"cnet_out{i}_net"], out[f"cnet_out{i}_inp"] = net, inp
        return out

    return run


def test_feature_and_context_encoders(reference, encoders):
    fixture, model, _, _ = reference
    outputs = encoders(model.variables)
    for name in ENCODER_OUTPUTS:
        assert_close(outputs[name], nchw_to_nhwc(fixture[name]), err_msg=name)


@pytest.mark.parametrize("network", ["fnet", "cnet"])
def test_parity_check_catches_a_perturbed_weight(reference, encoders, network):
    """The encoders' tolerance is tight enough: one weight of a residual block moved by 1e-3 fails it."""
    fixture, model, _, _ = reference
    params = dict(model.variables["params"])
    block = dict(params[network]["layer1.0"])
    conv1 = dict(block["conv1"])
    conv1["kernel"] = conv1["kernel"].at[1, 1, 0, 0].add(1e-3)
    block["conv1"] = conv1
    params[network] = dict(params[network], **{"layer1.0": block})
    outputs = encoders(dict(model.variables, params=params))
    caught = []
    for name in ENCODER_OUTPUTS:
        try:
            assert_close(outputs[name], nchw_to_nhwc(fixture[name]))
        except AssertionError:
            caught.append(name)
    wanted = [n for n in ENCODER_OUTPUTS if n.startswith("fmap" if network == "fnet" else "cnet")]
    assert caught == wanted, caught


def test_every_iteration_within_tolerance(reference):
    fixture, model, image1, image2 = reference
    iters = fixture["flow_predictions"].shape[0]
    disparity = np.asarray(model.predictions(image1, image2, iters))
    expected = -fixture["flow_predictions"][:, :, 0]
    assert disparity.shape == expected.shape
    errors = np.abs(disparity - expected).max(axis=(1, 2, 3))
    assert np.all(errors <= DISPARITY_PX), errors
    # and against the float64 run: no worse than the reference's own float32 noise plus tolerance
    errors64 = np.abs(disparity + fixture["flow_predictions_float64"][:, :, 0]).max(axis=(1, 2, 3))
    assert np.all(errors64 <= DISPARITY_PX), errors64


def test_test_mode_output(reference):
    fixture, model, image1, image2 = reference
    iters = fixture["flow_predictions"].shape[0]
    disparity = np.asarray(model.disparity(image1, image2, iters))
    assert_disparity_close(disparity, -fixture["flow_up_test_mode"][:, 0])
    assert_close(disparity, np.asarray(model.predictions(image1, image2, iters))[-1])


def test_bfloat16_stays_close(reference):
    fixture, model, image1, image2 = reference
    bf16 = rgbnir_jax.StereoModel(model.config, model.variables, compute_dtype="bfloat16")
    disparity = np.asarray(bf16.disparity(image1, image2, 6))
    assert disparity.dtype == np.float32
    expected = -fixture["flow_up_test_mode"][:, 0]
    assert np.abs(disparity - expected).mean() < 0.05 * (np.abs(expected).mean() + 1.0)


def test_xla_kernels_match_the_reference_too(reference):
    """The plain-lax kernel set (what accelerators get) passes the same bar as the default cpu set."""
    fixture, model, image1, image2 = reference
    iters = fixture["flow_predictions"].shape[0]
    xla = rgbnir_jax.StereoModel(model.config, model.variables, kernels="xla")
    assert_disparity_close(xla.disparity(image1, image2, iters), -fixture["flow_up_test_mode"][:, 0])
