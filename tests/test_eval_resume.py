"""An interrupted evaluation resumes where it stopped, with the same results; bad frames are counted."""

import json

import numpy as np
import pytest

from rgbnir_jax.evaluation import report
from rgbnir_jax.evaluation.methods import MethodRunner, select_methods
from rgbnir_jax.evaluation.runner import FRAMES_FILE, evaluate
from rgbnir_jax.evaluation.sequence import ProceduralSequence

METHODS = select_methods("sgbm-rgb,sgbm-nir,sgbm-ycbcr")


class CountingRunner(MethodRunner):
    """Counts the (frame, method) computations; raises KeyboardInterrupt (a crash) at call `crash_at`."""

    def __init__(self, crash_at=None):
        super().__init__()
        self.calls, self.crash_at = [], crash_at

    def disparity(self, method, frame, cache):
        if self.crash_at is not None and len(self.calls) == self.crash_at:
            raise KeyboardInterrupt
        self.calls.append((frame["frame_id"], method.name))
        return super().disparity(method, frame, cache)


@pytest.fixture(scope="module")
def sequence():
    return ProceduralSequence(2, (48, 64), seed=3, conditions=("day", "night"), lidar_points=200)


def test_resume_after_crash_recomputes_nothing_done(sequence, tmp_path):
    total = len(sequence) * len(METHODS)
    clean = CountingRunner()
    ref = report.aggregate(evaluate(sequence, clean, METHODS, tmp_path / "ref", identity="seq", progress=False))
    assert len(clean.calls) == total

    crashing = CountingRunner(crash_at=5)
    with pytest.raises(KeyboardInterrupt):
        evaluate(sequence, crashing, METHODS, tmp_path / "run", identity="seq", progress=False)
    done = [(r["frame_id"], r["method"]) for r in map(json.loads, open(tmp_path / "run" / FRAMES_FILE))]
    assert done == crashing.calls and len(done) == 5
    with open(tmp_path / "run" / FRAMES_FILE, "a") as f:
        f.write('{"kind": "result", "ind')  # a torn line, as a kill in the middle of a write leaves it

    resumed, said = CountingRunner(), []
    records = evaluate(sequence, resumed, METHODS, tmp_path / "run", identity="seq", progress=False,
                       say=said.append)
    assert said == [f"resuming {tmp_path / 'run'}: 1 of 4 frames already evaluated (their results in "
                    f"{FRAMES_FILE} are reused), 3 to go"]  # 5 results of 3 methods: one whole frame
    assert not set(resumed.calls) & set(done)
    assert len(resumed.calls) == total - 5
    assert report.aggregate(records) == ref
    assert set(ref) == {"day", "night", "all"}

    again = CountingRunner()
    evaluate(sequence, again, METHODS, tmp_path / "run", identity="seq", progress=False)
    assert again.calls == []


def test_other_dataset_in_same_out_is_refused(sequence, tmp_path):
    evaluate(sequence, MethodRunner(), METHODS[:1], tmp_path, identity="seq", progress=False)
    with pytest.raises(ValueError, match="out"):
        evaluate(sequence, MethodRunner(), METHODS[:1], tmp_path, identity="other", progress=False)
    evaluate(sequence, MethodRunner(), METHODS[:1], tmp_path, identity="other", progress=False, fresh=True)
    with pytest.raises(ValueError, match="max_depth_m"):  # other settings would mix incomparable records
        evaluate(sequence, MethodRunner(), METHODS[:1], tmp_path, identity="other", progress=False,
                 max_depth_m=5.0)
    with pytest.raises(ValueError, match="learned_fusion"):
        evaluate(sequence, MethodRunner(learned_fusion="view"), METHODS[:1], tmp_path, identity="other",
                 progress=False)


class Damaged:
    """Frame 0 unreadable, frame 1 without LiDAR points, frame 2 without dense ground truth."""

    def __init__(self, base):
        self.base = base

    def __len__(self):
        return len(self.base)

    def __getitem__(self, i):
        if i == 0:
            raise OSError("frame 0: truncated PNG")
        item = dict(self.base[i])
        if i == 1:
            item["lidar_uvd"] = np.zeros((0, 3), np.float32)
        if i == 2:
            item["disparity"] = np.full_like(item["disparity"], np.nan)
        return item


def test_bad_frames_are_counted(sequence, tmp_path):
    records = evaluate(Damaged(sequence), MethodRunner(), METHODS[:1], tmp_path, identity="d", progress=False)
    counts = report.count_problems(records, len(sequence), {"raft-rgb": "no weights"})
    assert counts["unreadable_frames"] == 1 and "truncated PNG" in counts["unreadable"][0]
    assert counts["frames_without_lidar"] == 1
    assert counts["frames_without_dense_gt"] == 1
    assert counts["frames_scored"] == counts["frames_run"] == len(sequence) - 1
    results = report.aggregate(records)
    assert results["all"]["sgbm-rgb"]["frames"] == len(sequence) - 1
    paths = report.write_report(tmp_path, results, counts, title="damaged")
    text = paths[2].read_text()
    assert "OpenCV StereoSGBM 3-way" in text  # the source column
    assert "unreadable: 1" in text and "without LiDAR points (no depth metrics): 1" in text


def test_the_bar_says_what_compiles_names_its_units_and_ends_its_line_before_an_interrupt(sequence, tmp_path,
                                                                                            capsys):
    import re

    evaluate(sequence, MethodRunner(), METHODS, tmp_path / "bar", identity="seq", progress=True)
    err = capsys.readouterr().err
    assert "eval: sgbm-ycbcr (compiling for 48 x 64)" in err  # a jnp fusion's first call at this size
    assert "eval: sgbm-rgb (compiling" not in err  # OpenCV only: nothing to compile
    assert re.search(r"sgbm-rgb \d+\.\d\d px EPE, sgbm-nir \d+\.\d\d px EPE", err), err  # not "=0.84px"
    with pytest.raises(KeyboardInterrupt):
        evaluate(sequence, CountingRunner(crash_at=4), METHODS, tmp_path / "stop", identity="seq", progress=True)
    assert capsys.readouterr().err.endswith("\n")  # the bar's line is ended: the interrupt message stays visible
