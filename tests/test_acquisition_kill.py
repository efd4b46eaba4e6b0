"""A capture killed with SIGKILL at random moments leaves only complete frames, the reader skips what it staged,
`recover` refuses to run beside a live capture, and the next capture continues."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np

from acquisition.__main__ import main
from acquisition.storage import recover_sequence
from acquisition.verify import verify_sequence
from conftest import REPO_ROOT
from rgbnir_jax.data.released import ReleasedDataset


def frame_folders(root) -> int:
    return sum(1 for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))


def test_sigkill_at_random_moments_leaves_only_complete_frames(tmp_path, capsys):
    rng = np.random.default_rng(7)
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    seen = 0
    for attempt in range(4):
        before = frame_folders(tmp_path)
        proc = subprocess.Popen(
            [sys.executable, "-m", "acquisition", "capture", "--simulate", "--scene", "pattern", "--frames", "100000",
             "--jitter-ms", "0.5", "--drop", "0.05", "--frames-per-file", "7", "--seed", str(attempt),
             "--out", str(tmp_path)], cwd=REPO_ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 30
        while frame_folders(tmp_path) < before + 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)  # until this run has committed a frame
        if attempt == 0:  # recover beside the live capture: refused with one line, the capture goes on
            capsys.readouterr()
            assert main(["recover", str(tmp_path)]) == 2
            err = capsys.readouterr().err.strip()
            assert "\n" not in err and f"in use by capture (pid {proc.pid}" in err
            for _ in range(10):  # verify beside the live capture never takes a frame being committed for lost
                live = verify_sequence(tmp_path)
                assert live.ok and not live.orphans, (live.broken, live.partial, live.orphans)
        time.sleep(rng.uniform(0.05, 1.2))
        assert proc.poll() is None, proc.stderr.read().decode()
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
        check = verify_sequence(tmp_path)
        assert check.ok and not check.orphans, (check.broken, check.partial, check.orphans)
        assert len(check.leftovers) <= 2  # at most the frame in flight: staged, or visible but uncommitted
        assert len(check.frames) > seen  # every run added frames and lost none of the earlier ones
        seen = len(check.frames)
        assert len(ReleasedDataset(tmp_path, filter_errors=False)) == seen  # the reader skips the leftovers
    report = recover_sequence(tmp_path)
    assert report.frames == seen
    assert verify_sequence(tmp_path).clean
    assert sorted(p.name for p in tmp_path.glob("*.hdf5")) == sorted(f"{i}.hdf5" for i in range(-(-seen // 7)))
