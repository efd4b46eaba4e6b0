"""MS-CAM and the feature fusions: names, batch-statistics semantics, and hand-checkable cases."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax.traverse_util import flatten_dict

from conftest import REPO_ROOT, fixture_state_dict, load_fixture, xla_flags
from rgbnir_jax.models.init import declared_shapes, unboxed_shapes
from rgbnir_jax.models.attention import FUSIONS, BatchStatNorm, canonical_fusion_name, make_fusion

C = 16


def _init(module, *inputs):
    """Parameter structure only (no compilation)."""
    return unboxed_shapes(declared_shapes(module, *inputs))


_JITTED = {}


def _apply(module, variables, *inputs):
    """`module.apply` under one cached jit per module (a compile per call would dominate the test time)."""
    key = id(module)
    if key not in _JITTED:
        _JITTED[key] = (module, jax.jit(module.apply))
    return _JITTED[key][1](variables, *inputs)


def _randomise(variables, seed=1):
    rng = np.random.default_rng(seed)
    return jax.tree_util.tree_map(lambda l: (0.3 * rng.normal(size=l.shape) + 0.5).astype(np.float32), variables)


def _maps(n=2, seed=0):
    rng = np.random.default_rng(seed)
    return tuple(jnp.asarray(rng.normal(size=(n, 5, 6, C)).astype(np.float32)) for _ in range(2))


def test_batch_stat_norm_normalises_with_the_current_batch():
    x = jnp.asarray(np.random.default_rng(0).normal(size=(3, 4, 5, 2)).astype(np.float32) * 7 + 3)
    norm = BatchStatNorm(eps=1e-5)
    variables = {"params": {"scale": jnp.array([2.0, 0.5]), "bias": jnp.array([1.0, -1.0])}}
    y = np.asarray(_apply(norm, variables, x))
    np.testing.assert_allclose(y.mean(axis=(0, 1, 2)), [1.0, -1.0], atol=1e-5)
    np.testing.assert_allclose(y.std(axis=(0, 1, 2)), [2.0, 0.5], rtol=1e-4)
    # One value per channel and sample (the global branch, batch of one): the result is the bias.
    single = _apply(norm, variables, x[:1, :1, :1])
    np.testing.assert_allclose(np.asarray(single).ravel(), [1.0, -1.0])


def test_sample_mode_groups_the_views_of_one_sample():
    x = np.random.default_rng(0).normal(size=(4, 3, 3, 2)).astype(np.float32)  # views=2, N=2: [l0, l1, r0, r1]
    variables = {"params": {"scale": jnp.ones(2), "bias": jnp.zeros(2)}}
    y = np.asarray(_apply(BatchStatNorm(stats="sample", views=2), variables, x))
    pair0 = y[[0, 2]]
    np.testing.assert_allclose(pair0.mean(axis=(0, 1, 2)), 0.0, atol=1e-5)
    np.testing.assert_allclose(pair0.std(axis=(0, 1, 2)), 1.0, rtol=1e-3)
    alone = np.asarray(_apply(BatchStatNorm(stats="batch"), variables, x[[0, 2]]))
    np.testing.assert_allclose(pair0, alone, atol=1e-5)


@pytest.mark.parametrize("name", ["bAFF", "AFF", "iAFF"])
def test_batch_mode_couples_samples_and_sample_mode_does_not(name):
    rgb, nir = _maps(2)
    base = make_fusion(name, C, stats="batch")
    variables = _randomise(_init(base, rgb, nir))
    changed_rgb = rgb.at[1].multiply(3.0)
    out = _apply(base, variables, rgb, nir)
    out_changed = _apply(base, variables, changed_rgb, nir)
    assert float(jnp.abs(out[0] - out_changed[0]).max()) > 1e-4  # the release: sample 0 depends on sample 1
    per_sample = make_fusion(name, C, stats="sample")
    a = _apply(per_sample, variables, rgb, nir)
    b = _apply(per_sample, variables, changed_rgb, nir)
    np.testing.assert_allclose(np.asarray(a[0]), np.asarray(b[0]), atol=1e-6)
    np.testing.assert_allclose(np.asarray(a[:1]), np.asarray(_apply(per_sample, variables, rgb[:1], nir[:1])),
                               atol=1e-5)


@pytest.mark.parametrize("name", ["bAFF", "iAFF", "add", "weight"])
def test_equal_inputs_are_a_fixed_point(name):
    # w * x + (1 - w) * x == x for the blends on the original features.
    x, _ = _maps(2)
    module = make_fusion(name, C)
    variables = _randomise(_init(module, x, x)) if name in ("bAFF", "iAFF") else {}
    np.testing.assert_allclose(np.asarray(_apply(module, variables, x, x)), np.asarray(x), atol=1e-5)


def test_parameter_free_fusions_by_hand():
    rgb = jnp.full((1, 1, 1, 2), 2.0)
    nir = jnp.full((1, 1, 1, 2), 6.0)
    expect = {"add": 4.0, "mul": 12.0, "weight": 0.25 * 2 + 0.75 * 6}
    for name, value in expect.items():
        np.testing.assert_allclose(np.asarray(_apply(make_fusion(name, 2), {}, rgb, nir)), value)


def test_aff_blends_the_reweighted_features():
    rgb, nir = _maps(2)
    baff, aff = make_fusion("bAFF", C), make_fusion("AFF", C)
    variables = _randomise(_init(baff, rgb, nir))
    assert float(jnp.abs(_apply(baff, variables, rgb, nir) - _apply(aff, variables, rgb, nir)).max()) > 1e-3


def test_concat_is_a_1x1_conv_of_both():
    rgb, nir = _maps(1)
    module = make_fusion("concat", C)
    variables = _randomise(_init(module, rgb, nir))
    kernel = variables["params"]["conv1"]["kernel"][0, 0]
    expect = jnp.concatenate([rgb, nir], -1) @ kernel + variables["params"]["conv1"]["bias"]
    np.testing.assert_allclose(np.asarray(_apply(module, variables, rgb, nir)), np.asarray(expect), atol=1e-4)


def test_parameter_names_are_the_releases():
    fixture = load_fixture("feature_fusion_bAFF_nir")
    released = {k[len("fusion."):] for k in fixture_state_dict(fixture) if k.startswith("fusion.")}
    rgb, nir = _maps(2)
    leaf = {"kernel": "weight", "scale": "weight", "bias": "bias"}
    ours = {".".join(p[:-1] + (leaf[p[-1]],)) for p in flatten_dict(_init(make_fusion("bAFF", C), rgb, nir)["params"])}
    assert ours == released
    iaff = flatten_dict(_init(make_fusion("iAFF", C), rgb, nir)["params"])
    assert {p[0] for p in iaff} == {"attention_1", "attention_2"}


def test_names_and_errors():
    assert canonical_fusion_name("baff") == "bAFF" and canonical_fusion_name("ConCat") == "ConCat"
    assert set(FUSIONS) == {"bAFF", "AFF", "iAFF", "ConCat", "add", "mul", "weight"}
    with pytest.raises(ValueError, match="fusion"):
        make_fusion("sum", C)
    with pytest.raises(ValueError, match="stats"):
        make_fusion("bAFF", C, stats="running")


_DEVICE_MODE = """
import jax, jax.numpy as jnp, numpy as np
from rgbnir_jax.models.attention import BatchStatNorm
assert jax.device_count() == 2
x = np.random.default_rng(0).normal(size=(8, 3, 3, 2)).astype(np.float32) * 5 + 2  # [l0..l3, r0..r3]
v = {"params": {"scale": jnp.ones(2), "bias": jnp.zeros(2)}}
y = np.asarray(BatchStatNorm(stats="device", views=2).apply(v, x))
share0, share1 = [0, 1, 4, 5], [2, 3, 6, 7]  # device d holds pairs 2d, 2d+1 and their right views
ref = [np.asarray(BatchStatNorm(stats="batch").apply(v, x[s])) for s in (share0, share1)]
print(max(float(np.abs(y[s] - r).max()) for s, r in zip((share0, share1), ref)))
"""


def test_device_mode_normalises_each_devices_share_of_both_views():
    x = np.random.default_rng(0).normal(size=(4, 3, 3, 2)).astype(np.float32)
    variables = {"params": {"scale": jnp.ones(2), "bias": jnp.zeros(2)}}
    one_device = np.asarray(_apply(BatchStatNorm(stats="device", views=2), variables, x))
    np.testing.assert_allclose(one_device, np.asarray(_apply(BatchStatNorm(stats="batch"), variables, x)), atol=1e-6)
    env = dict(os.environ, XLA_FLAGS=xla_flags("--xla_force_host_platform_device_count=2"), JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", _DEVICE_MODE], capture_output=True, text=True, env=env,
                         cwd=REPO_ROOT, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert float(out.stdout.split()[-1]) < 1e-5  # two devices: each share normalised on its own
