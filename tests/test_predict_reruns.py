"""`rgbnir-stereo` run again into one --out: complete pairs are skipped, interrupted, changed or damaged ones
redone, a run with other settings refused naming the setting, and files it did not write left alone."""

from __future__ import annotations

import os

import numpy as np
import pytest

import rgbnir_jax
from rgbnir_jax.data import write_png
from rgbnir_jax.files import atomic
from rgbnir_jax.predict import __main__ as cli
from rgbnir_jax.predict.__main__ import main
from rgbnir_jax.predict.resume import SETTINGS_FILE, RunRecord, run_settings

pytestmark = pytest.mark.filterwarnings("ignore::rgbnir_jax.inference.RandomWeightsWarning")  # tiny models
TINY = rgbnir_jax.RAFTStereoConfig(hidden_dims=(16, 16, 16), n_downsample=3, n_gru_layers=1, corr_levels=2,
                                   corr_radius=2, shared_backbone=True, valid_iters=2)


def _pairs(folder, n=3, h=32, w=48):
    for i in range(n):
        left = np.random.default_rng(i).integers(0, 256, (h, w, 3), dtype=np.uint8)
        write_png(folder / "l" / f"f{i}.png", left)
        write_png(folder / "r" / f"f{i}.png", np.roll(left, -3, axis=1))
    return ["--left", str(folder / "l" / "*.png"), "--right", str(folder / "r" / "*.png")]


@pytest.fixture
def counted(monkeypatch):
    """make_predictor replaced by a constant disparity per pair; returns the stems computed, in order."""
    computed: list[str] = []
    interrupt_at: list[str] = []

    def fn(pair):
        if pair.stem in interrupt_at:
            raise KeyboardInterrupt
        computed.append(pair.stem)
        return np.full(pair.rgb_left.shape[:2], 1.0 + len(computed), np.float32)
    monkeypatch.setattr(cli, "make_predictor", lambda args: cli.Predictor(fn, {"--method": args.method}, {}))
    return computed, interrupt_at


def test_ctrl_c_then_the_same_command_does_the_rest(tmp_path, counted, capsys):
    computed, interrupt_at = counted
    argv = _pairs(tmp_path) + ["--out", str(tmp_path / "out")]
    interrupt_at.append("f1")
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert "interrupted after 1 new pair;" in err and "the same command resumes, skipping the pairs already" in err
    assert computed == ["f0"]
    first = (tmp_path / "out" / "f0.npy").stat().st_mtime_ns
    interrupt_at.clear()
    assert main(argv) == 0
    assert computed == ["f0", "f1", "f2"]  # f0 not again
    assert (tmp_path / "out" / "f0.npy").stat().st_mtime_ns == first
    assert "wrote 2 disparity maps to" in capsys.readouterr().out
    assert main(argv) == 0  # all complete: nothing computed
    assert computed == ["f0", "f1", "f2"]
    assert "wrote 0 disparity maps" in (out := capsys.readouterr().out) and "reused 3 complete pairs" in out


def test_a_pair_killed_while_writing_is_redone(tmp_path, counted, monkeypatch, capsys):
    computed, _ = counted
    argv = _pairs(tmp_path, n=2) + ["--out", str(tmp_path / "out")]
    real_replace = os.replace

    def replace(src, dst):
        if os.path.basename(dst) == "f1_disp16.png":  # f1's .pfm and .npy are in place, the rest not
            raise KeyboardInterrupt
        real_replace(src, dst)
    monkeypatch.setattr(atomic.os, "replace", replace)
    assert main(argv) == 130
    assert not list((tmp_path / "out").glob(".*.partial")), "the interrupted write removes its temporary file"
    (tmp_path / "out" / ".f1_disp16.png.partial").write_bytes(b"half a PNG")  # what a kill leaves behind
    monkeypatch.setattr(atomic.os, "replace", real_replace)
    assert main(argv) == 0
    assert computed == ["f0", "f1", "f1"]  # f1 again, f0 not
    assert not list((tmp_path / "out").glob(".*.partial"))
    assert "reused 1 complete pair " in capsys.readouterr().out
    np.testing.assert_array_equal(np.load(tmp_path / "out" / "f1.npy"), 4.0)  # the redone one's value


def test_changed_inputs_and_damaged_outputs_are_redone(tmp_path, counted):
    computed, _ = counted
    argv = _pairs(tmp_path) + ["--out", str(tmp_path / "out")]
    assert main(argv) == 0
    write_png(tmp_path / "l" / "f1.png", np.zeros((32, 48, 3), np.uint8))  # a new left image for f1
    with open(tmp_path / "out" / "f2_disp16.png", "r+b") as f:  # a damaged output of f2
        f.truncate(10)
    assert main(argv) == 0
    assert computed == ["f0", "f1", "f2", "f1", "f2"]


def test_another_method_into_the_same_out_is_refused(tmp_path, capsys):
    argv = _pairs(tmp_path, n=1) + ["--out", str(tmp_path / "out")]
    assert main(argv + ["--method", "sgbm"]) == 0
    before = (tmp_path / "out" / "f0.npy").read_bytes()
    model = tmp_path / "tiny.npz"
    rgbnir_jax.load_stereo_model(None, TINY).save(model)
    capsys.readouterr()
    assert main(argv + ["--method", "raft", "--model", str(model)]) == 2  # refused before anything compiles
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"rgbnir-stereo: error: --out {tmp_path / 'out'} holds the results of a run with other "
                   "settings (--method: 'sgbm' then, 'raft' now); use another --out for these"], err
    assert (tmp_path / "out" / "f0.npy").read_bytes() == before
    assert main(argv + ["--method", "raft", "--model", str(model), "--out", str(tmp_path / "raft")]) == 0


def test_other_weights_iterations_or_dtype_are_named(tmp_path):
    model = rgbnir_jax.load_stereo_model(None, TINY)
    other = rgbnir_jax.load_stereo_model(None, TINY, seed=1)
    RunRecord(tmp_path, run_settings("raft", {"raft": model}, None))
    RunRecord(tmp_path, run_settings("raft", {"raft": model}, 2))  # 2 is the model's default: the same run
    cases = [(run_settings("raft", {"raft": model}, 3), "(--iters: 2 then, 3 now)"),
             (run_settings("raft", {"raft": other}, None), "(--model weights: 'sha256:"),
             (run_settings("raft", {"raft": rgbnir_jax.load_stereo_model(None, TINY, compute_dtype="bfloat16")},
                           None), "(--dtype: 'float32' then, 'bfloat16' now)")]
    for settings, named in cases:
        with pytest.raises(ValueError, match="use another --out") as error:
            RunRecord(tmp_path, settings)
        assert named in str(error.value), str(error.value)
    assert '"--iters": 2' in (tmp_path / SETTINGS_FILE).read_text()  # the first run's settings are kept


def test_a_file_it_did_not_write_is_kept(tmp_path, counted, capsys):
    computed, _ = counted
    argv = _pairs(tmp_path, n=2) + ["--out", str(tmp_path / "out")]
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "f1_colour.png").write_bytes(b"a user's picture")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "f1_colour.png exists and no rgbnir-stereo run recorded" in err[0], err
    assert "move it away or use another --out" in err[0]
    assert (tmp_path / "out" / "f1_colour.png").read_bytes() == b"a user's picture"
    assert computed == ["f0"]
