"""The run logger's TensorBoard events: the scalars reach the event file, and torch stays unimported."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest

from conftest import REPO_ROOT

LOG_ONE_STEP = """
import sys
from rgbnir_jax.training.logging import RunLogger
log = RunLogger(sys.argv[1], total_steps=1, start_step=0, batch_size=1, progress=False)
log.log(1, {"loss": 0.25})
log.close()
print("torch" in sys.modules)
import torch
print(torch.ones(2).sum().item() == 2.0)
"""


def test_tensorboard_scalars_are_written_without_importing_torch(tmp_path):
    if importlib.util.find_spec("torch") is None:
        pytest.skip("torch is not installed (the .[torch] extra): nothing could import it")
    run = subprocess.run([sys.executable, "-c", LOG_ONE_STEP, str(tmp_path)], capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=str(REPO_ROOT)), timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.split() == ["False", "True"]  # the logger left torch alone; it imports afterwards
    (events,) = (tmp_path / "tb").iterdir()
    data = events.read_bytes()
    assert b"train/loss" in data and b"train/samples_per_s" in data
