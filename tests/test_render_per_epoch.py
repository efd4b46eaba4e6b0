"""A fresh render per epoch (issue 26 item 2): the pass over the data reaches the sources, deterministically in
(seed, epoch, frame); the release's fixed renders as an option; the schedule counts passes in frames."""

from __future__ import annotations

import numpy as np
import pytest

from rgbnir_jax.contract import CONDITIONS
from rgbnir_jax.data.pipeline import make_pipeline
from rgbnir_jax.data.renders import RenderPolicy, read
from rgbnir_jax.training.data import Head, ProceduralSource, ScheduledSource


def test_render_index_per_epoch_and_fixed():
    fresh, fixed = RenderPolicy("per_epoch"), RenderPolicy("fixed", 10)
    assert [fresh.render_index(e) for e in range(4)] == [0, 1, 2, 3]
    assert fresh.render_index(3, 1, 2) == 7  # variant 1 of 2 per frame in epoch 3: 3 * 2 + 1
    assert [fixed.render_index(e) for e in (0, 9, 10, 23)] == [0, 9, 0, 3]
    # listing all 10 renders per frame (the release's item list): every epoch reads the same 10
    assert [fixed.render_index(5, k, 10) for k in (0, 7)] == [0, 7]
    with pytest.raises(ValueError, match="render mode"):
        RenderPolicy("sometimes")
    with pytest.raises(ValueError, match="renders_per_frame"):
        RenderPolicy("fixed", 0)


class Recorder:
    """Items that say which (index, epoch) was read."""

    def __init__(self, n, name):
        self.n, self.name = n, name

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        return self.at_epoch(i, 0)

    def at_epoch(self, i, epoch):
        if not 0 <= i < self.n:
            raise IndexError(i)
        return (self.name, int(i), int(epoch))


def test_the_pipeline_hands_each_pass_its_epoch():
    src = ProceduralSource(4, 24, 32, seed=3, render=True)
    batches = list(make_pipeline(src, batch_size=4, crop=(24, 32), seed=0, shuffle=True, num_epochs=3,
                                 augment=False))
    assert len(batches) == 3  # one batch = one epoch
    order = [sorted(b["frame_id"]) for b in batches]
    assert order == [[f"{i:06d}" for i in range(4)]] * 3  # every scene once per pass
    by_id = [dict(zip(b["frame_id"], range(4))) for b in batches]
    for i in range(4):
        rows = [b["rgb_left"][ids[f"{i:06d}"]] for b, ids in zip(batches, by_id)]
        disp = [b["disparity"][ids[f"{i:06d}"]] for b, ids in zip(batches, by_id)]
        assert not np.array_equal(rows[0], rows[1]) and not np.array_equal(rows[1], rows[2])  # new renders
        np.testing.assert_array_equal(disp[0], disp[2])  # same geometry
        # the condition goes round the four in turn, starting at scene i's
        assert [b["condition"][ids[f"{i:06d}"]] for b, ids in zip(batches, by_id)] == \
            [CONDITIONS[(i + e) % 4] for e in range(3)]
    # epoch e's render is the source's own at_epoch(i, e): deterministic in (seed, epoch, frame)
    k = by_id[2]["000001"]
    np.testing.assert_array_equal(batches[2]["nir_left"][k], src.at_epoch(1, 2)["nir_left"])
    np.testing.assert_array_equal(batches[0]["nir_left"][by_id[0]["000001"]], src[1]["nir_left"])


def test_per_epoch_renders_resume_exactly():
    def pipe():
        return make_pipeline(ProceduralSource(3, 24, 32, seed=1), batch_size=2, crop=(16, 32), seed=5,
                             num_epochs=None, augment=False)

    it = iter(pipe())
    for _ in range(2):
        next(it)
    state = it.get_state()
    expected = [next(it) for _ in range(3)]  # crosses into epochs 1 and 2
    again = iter(pipe())
    again.set_state(state)
    for want in expected:
        got = next(again)
        np.testing.assert_array_equal(got["rgb_right"], want["rgb_right"])
        assert list(got["condition"]) == list(want["condition"])


def test_fixed_renders_cycle_through_the_release_set():
    src = ProceduralSource(2, 24, 32, seed=0, render_policy=RenderPolicy("fixed", 2))
    np.testing.assert_array_equal(src.at_epoch(0, 2)["rgb_left"], src.at_epoch(0, 0)["rgb_left"])
    np.testing.assert_array_equal(src.at_epoch(1, 3)["nir_right"], src.at_epoch(1, 1)["nir_right"])
    assert not np.array_equal(src.at_epoch(0, 1)["rgb_left"], src.at_epoch(0, 0)["rgb_left"])
    assert src.at_epoch(0, 3)["render_index"] == 1


def test_sceneflow_dataset_renders_per_epoch(tmp_path):
    from conftest import cropped_sceneflow
    from rgbnir_jax.data.sceneflow import SceneFlowDataset

    cropped_sceneflow(tmp_path)
    ds = SceneFlowDataset(tmp_path / "sf", seed=4)
    first, again, second = ds.at_epoch(0, 0), ds[0], ds.at_epoch(0, 1)
    np.testing.assert_array_equal(first["nir_left"], again["nir_left"])  # ds[i] is epoch 0's render
    assert not np.array_equal(first["rgb_left"], second["rgb_left"]) and second["render_index"] == 1
    np.testing.assert_array_equal(first["rgb_left_clean"], second["rgb_left_clean"])  # the same target
    fixed = SceneFlowDataset(tmp_path / "sf", seed=4, render=RenderPolicy("fixed", 2))
    np.testing.assert_array_equal(fixed.at_epoch(0, 3)["rgb_left"], second["rgb_left"])  # 3 mod 2 = render 1


def test_the_schedule_counts_passes_in_frames_and_hands_them_on():
    first, a, b = Recorder(3, "first"), Recorder(2, "a"), Recorder(4, "b")
    ds = ScheduledSource(first, [a, b], [1, 1], first_epochs=2, length=40, seed=0, mix="concat")
    items = [ds[i] for i in range(40)]
    for p in range(2):  # two shuffled passes over the 3 first items, as pass 0 and 1
        assert sorted(items[3 * p:3 * p + 3]) == [("first", j, p) for j in range(3)]
    for q in range(5):  # then passes over the concatenation of a and b (6 items), numbered on from 2
        chunk = items[6 + 6 * q:12 + 6 * q]
        assert sorted(chunk) == sorted([("a", j, 2 + q) for j in range(2)] + [("b", j, 2 + q) for j in range(4)])
    # read past its length, the schedule goes on at position p * len + i
    assert ds.at_epoch(0, 1) == ScheduledSource(first, [a, b], [1, 1], first_epochs=2, length=80, seed=0,
                                                mix="concat")[40]
    weighted = ScheduledSource(first, [a, b], [0, 1], first_epochs=1, length=30, seed=0)
    rest = [weighted[i] for i in range(3, 30)]
    assert {name for name, _, _ in rest} == {"b"}
    assert [e for _, _, e in rest] == [1 + m // 6 for m in range(27)]  # mixture passes of 6 items


def test_head_keeps_the_first_fraction():
    assert len(Head(Recorder(70, "x"), 0.1)) == 7 and len(Head(Recorder(5, "x"), 0.5)) == 2
    head = Head(Recorder(10, "x"), 0.3)
    assert [head[i] for i in range(3)] == [("x", 0, 0), ("x", 1, 0), ("x", 2, 0)]
    assert read(head, 2, 4) == ("x", 2, 4)
    with pytest.raises(IndexError):
        head[3]
    with pytest.raises(ValueError, match="fraction"):
        Head(Recorder(10, "x"), 1.5)
