"""`python eval.py` end to end on a tiny built-in sequence, its pictures, the fused export and bad input."""

import json

import numpy as np
import pytest

from rgbnir_jax.evaluation import checkpoints
from rgbnir_jax.evaluation.cli import main

TINY = ["--frames-per-condition", "1", "--size", "48", "64", "--no-progress", "--checkpoints", "/nonexistent"]


def test_default_run_end_to_end(tmp_path, capsys):
    out, export = tmp_path / "eval", tmp_path / "fused"
    rc = main(TINY + ["--out", str(out), "--methods", "sgbm-rgb,sgbm-nir,sgbm-hsv,sgbm-ycbcr,raft-rgb",
                      "--export-fused", str(export)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "running 4 methods" in printed and "skipped raft-rgb: no weights" in printed
    results = json.loads((out / "results.json").read_text())
    assert set(results) == {"day", "night", "indoor", "dark-indoor", "all"}
    assert set(results["all"]) == {"sgbm-rgb", "sgbm-nir", "sgbm-hsv", "sgbm-ycbcr"}
    for condition in results:
        for values in results[condition].values():
            assert values["depth_rmse"] > 0 and 0 <= values["disp_lt3"] <= 1 and values["frames"] >= 1
    assert results["all"]["sgbm-rgb"]["frames"] == 4
    for name in ["metrics.png"] + [f"figure_{c}.png" for c in ("day", "night", "indoor", "dark-indoor")]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (out / "results.md").read_text()
    assert "| SGBM / NIR |" in table and "dark-indoor" in table
    assert (out / "results.csv").read_text().startswith("metric,method,day,night,indoor,dark-indoor,all")
    counts = json.loads((out / "counts.json").read_text())
    assert counts["frames_scored"] == 4 and "raft-rgb" in counts["skipped_methods"]
    for fusion in ("hsv", "ycbcr", "adaptive", "bayesian"):
        pngs = sorted((export / fusion / "images" / "left").glob("*.png"))
        assert [p.name for p in pngs] == ["dark-indoor-000.png", "day-000.png", "indoor-000.png", "night-000.png"]
        assert (export / fusion / "images" / "right" / "day-000.png").exists()
        assert (export / fusion / "cameras.txt").read_text().splitlines()[2].startswith("1 PINHOLE 64 48 64.0")
        assert "train: images/left" in (export / fusion / "data.yaml").read_text()


def test_missing_checkpoint_and_bad_data_are_clear_errors(tmp_path, capsys):
    assert main(TINY + ["--out", str(tmp_path), "--raft-stereo", str(tmp_path / "nope.pth")]) == 2
    assert "--raft-stereo: checkpoint" in capsys.readouterr().err
    assert main(TINY + ["--out", str(tmp_path), "--data", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(TINY + ["--out", str(tmp_path), "--methods", "raft-*"]) == 2
    assert "no method can run" in capsys.readouterr().err


def test_checkpoint_folder_is_searched(tmp_path):
    (tmp_path / "raftstereo-eth3d.pth").write_bytes(b"")
    (tmp_path / "raftstereo-middlebury.pth").write_bytes(b"")
    (tmp_path / "model_image_fusion.npz").write_bytes(b"")
    found, reasons = checkpoints.resolve_checkpoints(tmp_path)
    assert found["raft"].name == "raftstereo-middlebury.pth"
    assert found["image_fusion"].name == "model_image_fusion.npz"
    assert "--feature-fusion" in reasons["feature_fusion"]
    models, why = checkpoints.load_models(found, {"image_fusion"})
    assert models == {} and "could not load" in why["image_fusion"]


class _Stereo:
    """Stands in for StereoModel / FeatureFusionModel: records its inputs, returns a constant map."""

    def __init__(self):
        self.seen = []

    def disparity(self, *views, iters=None):
        self.seen.append(([np.shape(v) for v in views], float(np.mean(views[0])), iters))
        return np.full((1,) + np.shape(views[0])[:2], 3.0, np.float32)


class _Fusion:
    def fuse(self, rgb, nir):
        assert rgb.shape[0] == 1 and nir.shape[-1] == 1  # one view at a time
        return np.asarray(rgb, np.float32) * 0 + np.asarray(nir, np.float32)


def test_learned_methods_get_their_inputs():
    from rgbnir_jax.evaluation.methods import METHODS, MethodRunner
    from rgbnir_jax.evaluation.sequence import ProceduralSequence

    frame = ProceduralSequence(1, (48, 64), conditions=("night",), lidar_points=10)[0]
    raft, ff = _Stereo(), _Stereo()
    runner = MethodRunner({"raft": raft, "image_fusion": _Fusion(), "feature_fusion": ff}, raft_iters=3,
                          feature_fusion_iters=2)
    cache = {}
    for name in ("raft-nir", "raft-learned", "feature-fusion"):
        disp, _ = runner.disparity(METHODS[name], frame, cache)
        assert disp.shape == (48, 64) and disp.dtype == np.float32
    nir_mean = float(np.mean(frame["nir_left"]))
    assert raft.seen[0] == ([(48, 64, 3), (48, 64, 3)], pytest.approx(nir_mean), 3)  # NIR repeated to 3
    assert raft.seen[1][1] == pytest.approx(nir_mean)  # the learned fusion's output went in
    assert ff.seen[0][0] == [(48, 64, 3), (48, 64, 3), (48, 64, 1), (48, 64, 1)] and ff.seen[0][2] == 2
    assert MethodRunner().missing(METHODS["raft-learned"]) == ["image_fusion", "raft"]
