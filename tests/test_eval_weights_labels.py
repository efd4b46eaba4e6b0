"""eval.py's labels for learned rows (what the weights are, where they were trained) and its size caveat."""

import numpy as np

from rgbnir_jax.checkpoint import save_variables
from rgbnir_jax.evaluation import checkpoints
from rgbnir_jax.inference import DEMO_WEIGHTS

TRAINED = {"crop": [160, 224], "frame_size": [240, 320], "step": 2000,
           "data": "procedural scenes (4096, 240 x 320, the rig's geometry, rendered)"}


def _weights(tmp_path, trained=TRAINED):
    meta = {"kind": "raft_stereo", "config": None, "step": 2000} | ({"trained": trained} if trained else {})
    return save_variables(tmp_path / "w.npz", {"params": {"conv": {"kernel": np.zeros((1, 1, 1, 2), np.float32)}}},
                          meta)


def test_label_says_where_weights_were_trained(tmp_path):
    label = checkpoints.weights_label(_weights(tmp_path))
    assert label == ("; weights w.npz, trained here on 160 x 224 crops of 240 x 320 frames (procedural scenes "
                     "(4096, 240 x 320, the rig's geometry, rendered)) for 2000 steps")
    assert checkpoints.weights_label(_weights(tmp_path / "b", trained=None)) == "; weights w.npz"  # e.g. a .pth
    assert checkpoints.weights_label(None) == ""


def test_committed_demo_weights_are_labelled_as_demo():
    label = checkpoints.weights_label(DEMO_WEIGHTS["raft_stereo"])
    assert label.startswith("; demo weights") and label.endswith("not the paper's")


def test_size_caveat_only_far_from_the_training_size(tmp_path):
    path = _weights(tmp_path)
    assert checkpoints.size_caveat("raft", path, (240, 320)) == ""
    assert checkpoints.size_caveat("raft", path, (400, 600)) == ""  # under 2x
    line = checkpoints.size_caveat("raft", path, (540, 720))
    assert line.startswith("caveat: raft's weights were trained at 240 x 320, these frames are 540 x 720 (2.2x)")
    assert "0.4x" in checkpoints.size_caveat("raft", path, (96, 128))
    assert checkpoints.size_caveat("raft", _weights(tmp_path / "b", trained=None), (540, 720)) == ""
