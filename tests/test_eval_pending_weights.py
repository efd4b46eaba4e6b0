"""eval.py builds the weights of the methods after its first only when they first run: the files are read and
checked before the first result, the identity recorded in run.json is the loaded model's, and weights that
then do not fit end the run with the same one line as before, keeping the results so far."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import rgbnir_jax
from rgbnir_jax.checkpoint import tensor_digest, variables_to_state_dict
from rgbnir_jax.cli.evaluate import main
from rgbnir_jax.evaluation import checkpoints
from rgbnir_jax.evaluation.methods import METHODS, MethodRunner, WeightsError
from rgbnir_jax.evaluation.runner import FRAMES_FILE, read_records
from rgbnir_jax.inference import RandomWeightsWarning, StereoModel

TINY = rgbnir_jax.RAFTStereoConfig(hidden_dims=(16, 16, 16), n_downsample=3, n_gru_layers=1, corr_levels=2,
                                   corr_radius=2, shared_backbone=True, valid_iters=2)


def test_demo_weights_after_the_first_method_are_pending_with_the_loaded_identity():
    found, _ = checkpoints.resolve_checkpoints("/nonexistent")  # the demo weights
    models = checkpoints.open_models(found, {"raft", "image_fusion", "feature_fusion"}, {"raft"})
    assert isinstance(models["raft"], StereoModel)
    pending = models["image_fusion"]
    assert isinstance(pending, checkpoints.PendingModel) and isinstance(models["feature_fusion"],
                                                                          checkpoints.PendingModel)
    runner = MethodRunner(models)
    before = runner.model_identity("image_fusion")
    loaded = runner.model("image_fusion")  # built now, once
    assert runner.model("image_fusion") is loaded and runner.models["image_fusion"] is loaded
    # the demo files store float16 tensors: the digest is the loaded float32 variables'
    assert before["weights"] == tensor_digest(variables_to_state_dict(loaded.variables))
    assert before == MethodRunner({"image_fusion": loaded}).model_identity("image_fusion")
    assert pending.config == loaded.config and before["kernels"] == loaded.kernels.name


def _mismatched_fusion(path):
    """An HSVNet file `model.save` wrote (instance-norm encoder) whose stored architecture says batch norms:
    readable, its digest intact, its tensors short of the batch norms' (what changing the code could do)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RandomWeightsWarning)
        rgbnir_jax.load_image_fusion_model(None).save(path)
    arrays = dict(np.load(path))
    meta = json.loads(str(arrays["meta_json"]))
    arrays["meta_json"] = np.array(json.dumps({**meta, "config": {"encoder_norm": "batch"}}))
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def test_a_pending_model_that_does_not_fit_is_a_weights_error(tmp_path):
    path = _mismatched_fusion(tmp_path / "fusion.npz")
    runner = MethodRunner(checkpoints.open_models({"image_fusion": path}, {"image_fusion"}, set()))
    assert isinstance(runner.models["image_fusion"], checkpoints.PendingModel)  # read and checked: fine so far
    frame = {"rgb_left": np.zeros((32, 32, 3), np.uint8), "rgb_right": np.zeros((32, 32, 3), np.uint8),
             "nir_left": np.zeros((32, 32, 1), np.uint8), "nir_right": np.zeros((32, 32, 1), np.uint8)}
    with pytest.raises(WeightsError, match=f"--image-fusion: could not load {path}: .*does not fit"):
        runner.disparity(METHODS["sgbm-learned"], frame, {})


def test_eval_ends_on_pending_weights_that_do_not_fit_with_one_line(tmp_path, capsys):
    raft = tmp_path / "raft.npz"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RandomWeightsWarning)
        rgbnir_jax.load_stereo_model(None, TINY).save(raft)
    fusion = _mismatched_fusion(tmp_path / "fusion.npz")
    out = tmp_path / "out"
    rc = main(["--frames-per-condition", "1", "--size", "32", "32", "--max-frames", "1", "--no-progress",
               "--no-figures", "--checkpoints", "/nonexistent", "--no-demo", "--methods", "raft-rgb,raft-learned",
               "--raft-stereo", str(raft), "--image-fusion", str(fusion), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f"eval.py: error: --image-fusion: could not load {fusion}: ") and "does not fit" in err[0]
    records = read_records(out / FRAMES_FILE)  # the first method's result is kept, to resume from
    assert [(r["kind"], r["method"]) for r in records] == [("result", "raft-rgb")]
