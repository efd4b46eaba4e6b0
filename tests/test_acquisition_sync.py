"""The four-stream synchroniser, the clock offset estimator and LiDAR pairing (property tests over jitter/drops)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from acquisition.clock import ClockOffsetEstimator
from acquisition.streams import STREAM_NAMES, ImageFrame, LidarScan, camera_of
from acquisition.sync import FrameSynchroniser

PERIOD_NS = 100_000_000
TOLERANCE_NS = 1_000_000
IMAGE = np.zeros((2, 2, 3), np.uint8)


class FixedOffset:
    """An estimator that knows the right camera's offset exactly."""

    def __init__(self, offset_ns: int):
        self.offset = offset_ns

    def observe(self, stream, timestamp_ns):
        pass

    def offset_at(self, timestamp_ns):
        return self.offset


def frame(stream: str, t: int, k: int) -> ImageFrame:
    return ImageFrame(stream, t, IMAGE, 1000.0, 0.0, frame_number=k)


trigger = st.fixed_dictionaries({s: st.one_of(st.none(), st.tuples(
    st.integers(-1_600_000, 1_600_000),  # timestamp jitter, ns
    st.integers(0, 45_000_000)))  # arrival delay, ns
    for s in STREAM_NAMES})


@settings(max_examples=150, deadline=None)
@given(triggers=st.lists(trigger, min_size=1, max_size=25), offset_ns=st.integers(-5_000_000, 5_000_000))
def test_emits_exactly_the_triggers_within_tolerance(triggers, offset_ns):
    events = []
    complete_and_tight = set()
    delivered = set()
    for k, streams in enumerate(triggers):
        corrected = {}
        for s, item in streams.items():
            if item is None:
                continue
            jitter, delay = item
            shift = offset_ns if camera_of(s) == "right" else 0
            t = k * PERIOD_NS + jitter + shift
            corrected[s] = t - shift
            events.append((k * PERIOD_NS + delay, len(events), frame(s, t, k)))
        if corrected:
            delivered.add(k)
        if len(corrected) == 4 and max(corrected.values()) - min(corrected.values()) <= TOLERANCE_NS:
            complete_and_tight.add(k)
    sync = FrameSynchroniser(tolerance_ns=TOLERANCE_NS, use_lidar=False, estimator=FixedOffset(offset_ns))
    out = []
    for _, _, event in sorted(events, key=lambda e: (e[0], e[1])):
        out += sync.push(event)
    out += sync.flush()
    emitted = set()
    for group in out:
        numbers = {f.frame_number for f in group.images.values()}
        assert len(numbers) == 1, "a group mixes triggers"
        assert group.spread_ns <= TOLERANCE_NS
        assert group.correction_ns == -offset_ns
        emitted |= numbers
    assert emitted == complete_and_tight  # nothing within tolerance lost, nothing outside it emitted
    stats = sync.stats
    assert stats.emitted + stats.incomplete_groups + stats.out_of_tolerance_groups == len(delivered)
    assert sync.queued_frames == 0


def test_stalled_stream_keeps_memory_bounded():
    sync = FrameSynchroniser(max_queue=8, require_lidar=True)
    most = 0
    emitted = 0
    for k in range(2000):
        t = k * PERIOD_NS
        for s in STREAM_NAMES:
            if s == "nir_right" and k >= 5:
                continue  # this stream stalls for good
            emitted += len(sync.push(frame(s, t, k)))
        if k < 3:
            emitted += len(sync.push(LidarScan(t + 10_000_000, np.zeros((1, 3), np.float32))))
        most = max(most, sync.queued_frames)
    assert most <= 4 * 8 + 16  # image queues plus groups waiting for LiDAR
    assert sync.stats.overflow_frames > 0
    assert emitted == 3 and sync.stats.emitted == 3  # triggers 0-2: before the stall and with a scan


def test_stalled_lidar_keeps_pending_groups_bounded():
    sync = FrameSynchroniser(require_lidar=False)
    out = []
    for k in range(500):
        for s in STREAM_NAMES:
            out += sync.push(frame(s, k * PERIOD_NS, k))
        assert sync.queued_frames <= 16 + 4
    assert len(out) >= 500 - 16 and all(group.lidar is None for group in out)
    assert sync.stats.lidar_unpaired == len(out)


def test_lidar_pairs_the_nearest_scan_within_bound():
    sync = FrameSynchroniser(lidar_bound_ns=30_000_000)
    out = []
    scan_times = [0 + 20_000_000, PERIOD_NS + 45_000_000, 2 * PERIOD_NS - 10_000_000, 3 * PERIOD_NS + 60_000_000]
    for k in range(3):
        for s in STREAM_NAMES:
            out += sync.push(frame(s, k * PERIOD_NS, k))
    for t in scan_times:
        out += sync.push(LidarScan(t, np.zeros((1, 3), np.float32)))
    out += sync.flush()
    # trigger 0 -> scan at +20 ms; trigger 1 has +45 ms (too far) and +90 ms -> none; trigger 2 -> -10 ms
    assert [g.images["rgb_left"].frame_number for g in out] == [0, 2]
    assert [g.lidar.timestamp_ns for g in out] == [scan_times[0], scan_times[2]]
    assert sync.stats.lidar_unpaired == 1


def test_estimator_recovers_offset_and_drift_and_grouping_follows():
    rng = np.random.default_rng(0)
    offset_ns, drift_ppm = 4_000_000, 20.0
    sync = FrameSynchroniser(use_lidar=False)
    out = []
    n = 400
    for k in range(n):
        true = k * PERIOD_NS
        for s in STREAM_NAMES:
            shift = offset_ns + drift_ppm * 1e-6 * true if camera_of(s) == "right" else 0
            out += sync.push(frame(s, int(true + shift + rng.uniform(-1e5, 1e5)), k))
    out += sync.flush()
    est = sync.estimator
    true_end = offset_ns + drift_ppm * 1e-6 * (n - 1) * PERIOD_NS
    assert abs(est.offset_ns - true_end) < 50_000
    assert abs(est.drift_ppm - drift_ppm) < 3.0
    assert est.delay_correction_ns == -est.offset_ns
    assert len(out) >= n - 5  # only the warm-up triggers are lost
    assert all(g.spread_ns <= TOLERANCE_NS for g in out)


def test_estimator_pairs_regardless_of_arrival_order():
    est = ClockOffsetEstimator(min_pairs=2)
    for k in range(6):
        t = k * PERIOD_NS
        est.observe("rgb_right", t + 3_000_000)  # right arrives first
        est.observe("rgb_left", t)
    assert est.ready and est.pair_count == 6 and est.offset_ns == 3_000_000


def test_out_of_order_frames_are_discarded_and_counted():
    sync = FrameSynchroniser(use_lidar=False, correct_clock=False)
    sync.push(frame("rgb_left", PERIOD_NS, 1))
    sync.push(frame("rgb_left", 0, 0))
    assert sync.stats.out_of_order_frames == 1


@pytest.mark.parametrize("kwargs, name", [({"tolerance_ns": 0}, "tolerance_ns"), ({"max_queue": 0}, "max_queue"),
                                          ({"group_window_ns": 10}, "group_window_ns")])
def test_bad_arguments_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name):
        FrameSynchroniser(**kwargs)


def test_bad_event_and_stream_are_rejected():
    with pytest.raises(ValueError, match="event"):
        FrameSynchroniser().push("frame")
    with pytest.raises(ValueError, match="stream"):
        frame("thermal_left", 0, 0)
