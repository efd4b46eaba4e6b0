"""A fresh fusion is initialised as the release's net/fusion.py initialises it: the local attention's convs
Kaiming-normal (fan-out, relu), the global attention's Xavier-normal x 0.1, biases PyTorch's default uniform,
batch norms scale 1, bias 0.  Checked on the statistics of the drawn kernels, both drawing paths."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rgbnir_jax
from rgbnir_jax.checkpoint import path_names, torch_key
from rgbnir_jax.models.attention import BAFF
from rgbnir_jax.models.init import declared_shapes, fresh_variables, std_or_bound, unboxed_shapes

C, R = 256, 4  # the released fusion's width and reduction: 16384 samples per kernel


def _by_key(variables):
    return {torch_key(path_names(p)): np.asarray(v, np.float64)
            for p, v in jax.tree_util.tree_flatten_with_path(variables)[0]}


def _fresh_baff(how: str):
    module = BAFF(C, R)
    x = jnp.zeros((2, 4, 4, C))
    if how == "host":
        return _by_key(fresh_variables(declared_shapes(module, x, x), seed=5))
    return _by_key(unboxed_shapes(module.init(jax.random.PRNGKey(5), x, x)))


def _check_normal(w, std, what):
    n = w.size
    # the sample std's own standard error is std / sqrt(2 n), the mean's std / sqrt(n): 5 of each
    assert abs(w.std() - std) < 5 * std / np.sqrt(2 * n), f"{what}: std {w.std():.5g}, expected {std:.5g}"
    assert abs(w.mean()) < 5 * std / np.sqrt(n), f"{what}: mean {w.mean():.3g}"
    kurtosis = np.mean((w - w.mean()) ** 4) / w.var() ** 2  # 3 for a normal, 1.8 for a uniform
    assert abs(kurtosis - 3.0) < 5 * np.sqrt(24 / n), f"{what}: kurtosis {kurtosis:.3f}, not normal"


@pytest.mark.parametrize("how", ["host", "flax"])
def test_fusion_kernels_follow_the_release(how):
    v = _fresh_baff(how)
    for cam in ("attention_rgb", "attention_nir", "attention_fusion"):
        for branch, conv, c_in, c_out in [(b, i, *io) for b in ("local", "global")
                                          for i, io in ((1, (C, C // R)), (2, (C // R, C)))]:
            prefix = f"{cam}.{branch}_attention.{branch}_conv{conv}"
            w, b = v[prefix + ".weight"], v[prefix + ".bias"]
            assert w.shape == (1, 1, c_in, c_out)
            std = np.sqrt(2.0 / c_out) if branch == "local" else 0.1 * np.sqrt(2.0 / (c_in + c_out))
            assert std_or_bound("kaiming_fan_out" if branch == "local" else "xavier_normal_0.1", c_in, c_out) \
                == pytest.approx(std)
            _check_normal(w, std, prefix)
            bound = 1 / np.sqrt(c_in)  # nn.Conv2d's default bias, which the release leaves alone
            assert np.abs(b).max() <= bound and abs(b.std() - bound / np.sqrt(3)) < 6 * bound / np.sqrt(b.size)
            for bn in (1, 2):
                norm = f"{cam}.{branch}_attention.{branch}_bn{bn}"
                assert np.all(v[norm + ".weight"] == 1) and np.all(v[norm + ".bias"] == 0)


def test_the_models_fusions_start_that_way():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rgbnir_jax.RandomWeightsWarning)
        hsv = _by_key(rgbnir_jax.load_image_fusion_model(None, seed=2).variables)
    w = hsv["fusion.attention_fusion.global_attention.global_conv1.weight"]
    _check_normal(w, 0.1 * np.sqrt(2.0 / (256 + 64)), "HSVNet global_conv1")
    w = hsv["fusion.attention_rgb.local_attention.local_conv2.weight"]
    _check_normal(w, np.sqrt(2.0 / 256), "HSVNet local_conv2")
    # channel_reduction keeps PyTorch's default (the release's ResidualBlock sets nothing)
    w = hsv["channel_reduction.2.weight"]
    bound = 1 / np.sqrt(64 * 9)
    assert np.abs(w).max() <= bound and w.std() == pytest.approx(bound / np.sqrt(3), rel=0.2)
