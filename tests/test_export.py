"""Export round trips: the `jax.export` artifact and the ONNX graph (onnxruntime) against the jitted model.

RAFT-Stereo in its realtime configuration and a small feature-fusion model, fresh weights, at sizes that need
padding (the pad and crop are part of the exported graph).  ONNX needs the `[export]` extra.
"""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import rgbnir_jax
from rgbnir_jax import export

H, W, ITERS = 60, 90, 2  # padded to 64 x 96 inside the graph
TOLERANCE = 1e-3  # px
SMALL_FF = rgbnir_jax.FeatureFusionConfig(hidden_dims=(32, 32, 32), n_downsample=3, n_gru_layers=1,
                                          corr_levels=2, valid_iters=2)


def stereo_pair(n=1, h=H, w=W, shift=4, seed=0):
    rng = np.random.default_rng(seed)
    wide = rng.uniform(0, 255, (n, h, w + shift, 3)).astype(np.float32)
    return wide[:, :, shift:], wide[:, :, :w]


@pytest.fixture(scope="module")
def realtime():
    return rgbnir_jax.load_stereo_model(None, rgbnir_jax.RAFTStereoConfig.realtime(), seed=3)


@pytest.fixture(scope="module")
def fusion():
    return rgbnir_jax.load_feature_fusion_model(None, SMALL_FF, seed=4)


def fusion_inputs(n=1):
    left, right = stereo_pair(n)
    return left, right, left[..., 1:2], right[..., 1:2]


def test_stablehlo_round_trip_realtime(realtime, tmp_path):
    path = tmp_path / "realtime.jaxexport"
    exported = export.export_stablehlo(realtime, path, height=H, width=W, iters=ITERS)
    assert [a.shape for a in exported.in_avals] == [(1, H, W, 3)] * 2
    assert [a.shape for a in exported.out_avals] == [(1, H, W)]
    left, right = stereo_pair()
    fn = export.load_exported(path)
    assert fn.input_names == ("left", "right")
    out = np.asarray(fn(left, right))
    expected = np.asarray(realtime.disparity(left, right, ITERS))
    assert out.shape == (1, H, W)
    assert np.abs(out - expected).max() < TOLERANCE
    assert np.abs(expected).max() > 0.01  # not a trivially zero answer
    np.testing.assert_array_equal(np.asarray(fn(left[0].astype(np.uint8), right[0].astype(np.uint8))),
                                  np.asarray(fn(left.astype(np.uint8), right.astype(np.uint8))))  # (H, W, 3)
    with pytest.raises(ValueError, match="right"):
        fn(left, right[:, :-1])
    with pytest.raises(ValueError, match="2 inputs"):
        fn(left)


def test_stablehlo_artifact_runs_without_the_model_code(realtime, tmp_path):
    path = tmp_path / "realtime.jaxexport"
    export.export_stablehlo(realtime, path, height=H, width=W, iters=ITERS)
    left, right = stereo_pair(seed=1)
    np.savez(tmp_path / "inputs.npz", left=left, right=right)
    script = textwrap.dedent(f"""
        import sys, numpy as np, jax
        exported = jax.export.deserialize(bytearray(open({str(path)!r}, "rb").read()))
        inputs = np.load({str(tmp_path / "inputs.npz")!r})
        np.save({str(tmp_path / "out.npy")!r}, np.asarray(exported.call(inputs["left"], inputs["right"])))
        assert not any(m.startswith("rgbnir_jax") for m in sys.modules), "the model code was imported"
    """)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run([sys.executable, "-c", script], check=True, cwd=tmp_path, env=env, timeout=300)
    expected = np.asarray(realtime.disparity(left, right, ITERS))
    assert np.abs(np.load(tmp_path / "out.npy") - expected).max() < TOLERANCE


def test_stablehlo_warm_start_and_feature_fusion(realtime, fusion, tmp_path):
    left, right = stereo_pair()
    init = np.full((1, H, W), 4.0, np.float32)
    export.export_stablehlo(realtime, tmp_path / "warm", height=H, width=W, iters=ITERS, warm_start=True)
    warm = export.load_exported(tmp_path / "warm")
    assert warm.input_names == ("left", "right", "init")
    assert np.abs(warm(left, right, init) - realtime.disparity(left, right, ITERS, init=init)).max() < TOLERANCE

    images = fusion_inputs(2)
    export.export_stablehlo(fusion, tmp_path / "ff", height=H, width=W, iters=ITERS, batch=2)
    fn = export.load_exported(tmp_path / "ff")
    assert fn.input_names == ("rgb_left", "rgb_right", "nir_left", "nir_right")
    assert np.abs(fn(*images) - fusion.disparity(*images, ITERS)).max() < TOLERANCE


def test_bad_arguments_are_refused_naming_them(realtime, tmp_path):
    for kwargs, name in ((dict(height=0, width=W, iters=1), "height"), (dict(height=H, width=W, iters=0), "iters"),
                         (dict(height=H, width=W, iters=1, batch=-1), "batch")):
        with pytest.raises(ValueError, match=name):
            export.export_stablehlo(realtime, tmp_path / "x", **kwargs)
    with pytest.raises(ValueError, match="model"):
        export.export_stablehlo(rgbnir_jax.load_image_fusion_model(None), tmp_path / "x", height=H, width=W,
                                iters=1)


def test_onnx_round_trip_realtime(realtime, tmp_path, capfd):
    pytest.importorskip("jax2onnx")
    onnxruntime = pytest.importorskip("onnxruntime")
    path = export.to_onnx(realtime, tmp_path / "realtime.onnx", height=H, width=W, iters=ITERS)
    capfd.readouterr()
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])  # default logging
    warnings = capfd.readouterr().err
    assert "Removing initializer" not in warnings, warnings[:2000]  # the unused ones are not written
    assert [(i.name, i.shape, i.type) for i in session.get_inputs()] == \
        [("left", [1, H, W, 3], "tensor(float)"), ("right", [1, H, W, 3], "tensor(float)")]
    assert [(o.name, o.shape) for o in session.get_outputs()] == [("disparity", [1, H, W])]
    for seed in (0, 1):
        left, right = stereo_pair(seed=seed)
        (out,) = session.run(None, {"left": left, "right": right})
        expected = np.asarray(realtime.disparity(left, right, ITERS))
        assert out.shape == (1, H, W) and out.dtype == np.float32
        assert np.abs(out - expected).max() < TOLERANCE


def test_bfloat16_exports_through_jax_export_and_onnx_refuses_it(realtime, tmp_path):
    # lowering only (compiling bfloat16 twice is slow on 2 cores; run by hand it matched within 1e-3 px)
    bf16 = rgbnir_jax.StereoModel(realtime.config, realtime.variables, "bfloat16")
    export.export_stablehlo(bf16, tmp_path / "bf16", height=H, width=W, iters=ITERS)
    fn = export.load_exported(tmp_path / "bf16")
    assert [a.shape for a in fn.exported.out_avals] == [(1, H, W)] and "bf16" in fn.exported.mlir_module()
    pytest.importorskip("jax2onnx")
    with pytest.raises(ValueError, match="compute_dtype"):
        export.to_onnx(bf16, tmp_path / "bf16.onnx", height=H, width=W, iters=ITERS)


def test_onnx_round_trip_feature_fusion(fusion, tmp_path):
    pytest.importorskip("jax2onnx")
    pytest.importorskip("onnxruntime")
    path = export.to_onnx(fusion, tmp_path / "ff.onnx", height=H, width=W, iters=ITERS, warm_start=True)
    fn = export.load_onnx(path, threads=1)
    assert fn.input_names == ("rgb_left", "rgb_right", "nir_left", "nir_right", "init")
    images = fusion_inputs()
    init = np.full((1, H, W), 4.0, np.float32)
    out = fn(*images, init)
    assert out.shape == (1, H, W)
    assert np.abs(out - fusion.disparity(*images, ITERS, init=init)).max() < TOLERANCE
