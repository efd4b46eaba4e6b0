"""Four-stream synchroniser: one frame = the four images of a trigger whose timestamps lie within a tolerance.

Each stream has a bounded queue.  Right-camera timestamps are first corrected onto the left camera's clock with
the running ClockOffsetEstimator.  The head (oldest) frames of the queues are then compared:
- all four present and spread (max - min) <= tolerance: emitted as one group;
- otherwise the earliest head is given up once no frame still to come can join it within tolerance (another
  stream's head, or its newest timestamp, is past it by more than the tolerance).  Every head within
  `group_window_ns` of it goes with it: they are the same trigger.  The group counts as out of tolerance when
  its members already spread beyond the tolerance, else as incomplete.  Stragglers of a given-up trigger that
  arrive later are discarded without being counted as another group.
This never gives up a trigger whose four frames all arrive (in order per stream) within tolerance, provided the
frame period exceeds twice `group_window_ns`.  Emitted groups are then paired with the nearest LiDAR scan.
"""

from __future__ import annotations

import collections
import dataclasses

from acquisition.clock import ClockOffsetEstimator
from acquisition.lidar_pairing import LidarPairer
from acquisition.streams import STREAM_NAMES, Event, ImageFrame, LidarScan, camera_of


@dataclasses.dataclass(frozen=True)
class SyncedFrame:
    """One synchronised capture.  timestamps_ns: per stream, on the left camera's clock (ns); correction_ns: what
    was added to the right camera's device timestamp (of its RGB frame); lidar: the nearest scan, or None when not required."""

    images: dict[str, ImageFrame]
    timestamps_ns: dict[str, int]
    correction_ns: int
    lidar: LidarScan | None = None

    @property
    def time_ns(self) -> int:
        """The group's time: the mean of its four corrected timestamps (ns)."""
        return sum(self.timestamps_ns.values()) // len(self.timestamps_ns)

    @property
    def spread_ns(self) -> int:
        return max(self.timestamps_ns.values()) - min(self.timestamps_ns.values())


@dataclasses.dataclass
class SyncStats:
    """Counters of the synchroniser (groups are triggers, frames are single images)."""

    frames_in: int = 0
    emitted: int = 0
    incomplete_groups: int = 0
    out_of_tolerance_groups: int = 0
    discarded_frames: int = 0
    overflow_frames: int = 0
    out_of_order_frames: int = 0
    lidar_unpaired: int = 0

    @property
    def dropped_groups(self) -> int:
        return self.incomplete_groups + self.out_of_tolerance_groups + self.lidar_unpaired


class FrameSynchroniser:
    """Group frames of the four streams; `push(event)` returns the SyncedFrames that became final.

    tolerance_ns: largest allowed spread of the four corrected timestamps (1 ms).  lidar_bound_ns: largest
    allowed |scan time - group time|.  max_queue: frames held per stream (memory bound).  group_window_ns: how
    far apart frames of one trigger can be (must stay under half the frame period).  correct_clock: group on
    right-camera timestamps corrected by the estimated offset (else on raw device timestamps).
    """

    def __init__(self, tolerance_ns: int = 1_000_000, lidar_bound_ns: int = 50_000_000, max_queue: int = 8,
                 group_window_ns: int = 20_000_000, require_lidar: bool = True, use_lidar: bool = True,
                 correct_clock: bool = True, estimator: ClockOffsetEstimator | None = None):
        if tolerance_ns <= 0:
            raise ValueError(f"tolerance_ns must be positive, got {tolerance_ns}")
        if max_queue < 1:
            raise ValueError(f"max_queue must be at least 1, got {max_queue}")
        if group_window_ns < tolerance_ns:
            raise ValueError(f"group_window_ns ({group_window_ns}) must be at least tolerance_ns ({tolerance_ns})")
        self.tolerance_ns = int(tolerance_ns)
        self.group_window_ns = int(group_window_ns)
        self.correct_clock = correct_clock
        self.estimator = estimator or ClockOffsetEstimator(gate_ns=group_window_ns)
        self.stats = SyncStats()
        self._queues = {s: collections.deque() for s in STREAM_NAMES}
        self._max_queue = int(max_queue)
        self._newest = {s: None for s in STREAM_NAMES}  # newest corrected timestamp accepted per stream
        self._given_up_until = None  # stragglers of a given-up trigger at or before this time are discarded
        self._ready: list[SyncedFrame] = []
        self._lidar = (LidarPairer(lambda g: g.time_ns, self._on_lidar_decided, bound_ns=lidar_bound_ns,
                                   require=require_lidar) if use_lidar else None)

    @property
    def queued_frames(self) -> int:
        """Frames held in all queues (images and groups waiting for LiDAR); bounded whatever the input."""
        return sum(len(q) for q in self._queues.values()) + (self._lidar.pending if self._lidar else 0)

    def push(self, event: Event) -> list[SyncedFrame]:
        if isinstance(event, LidarScan):
            if self._lidar is not None:
                self._lidar.push_scan(event)
        elif isinstance(event, ImageFrame):
            self._push_image(event)
        else:
            raise ValueError(f"event must be an ImageFrame or LidarScan, got {type(event).__name__}")
        return self._take_ready()

    def flush(self) -> list[SyncedFrame]:
        """End of input: emit what can still be emitted, give up the rest."""
        self._process(final=True)
        if self._lidar is not None:
            self._lidar.flush()
        return self._take_ready()

    def _take_ready(self) -> list[SyncedFrame]:
        ready, self._ready = self._ready, []
        if self._lidar is not None:
            self.stats.lidar_unpaired = self._lidar.stats.unpaired
        return ready

    def _correction_for(self, frame: ImageFrame) -> int:
        if not self.correct_clock or camera_of(frame.stream) == "left":
            return 0
        return -self.estimator.offset_at(frame.timestamp_ns)

    def _push_image(self, frame: ImageFrame) -> None:
        self.stats.frames_in += 1
        self.estimator.observe(frame.stream, frame.timestamp_ns)
        t = frame.timestamp_ns + self._correction_for(frame)
        newest = self._newest[frame.stream]
        if newest is not None and t <= newest:
            self.stats.out_of_order_frames += 1
            return
        self._newest[frame.stream] = t
        if self._given_up_until is not None and t <= self._given_up_until:
            self.stats.discarded_frames += 1
            return
        queue = self._queues[frame.stream]
        queue.append((t, frame))
        if len(queue) > self._max_queue:  # a stalled stream: the others cannot grow without bound
            queue.popleft()
            self.stats.overflow_frames += 1
        self._process(final=False)

    def _process(self, final: bool) -> None:
        while any(self._queues.values()):
            heads = {s: q[0][0] for s, q in self._queues.items() if q}
            earliest = min(heads.values())
            if len(heads) == len(STREAM_NAMES) and max(heads.values()) - earliest <= self.tolerance_ns:
                self._emit()
                continue
            cannot_join = any(
                (heads[s] if s in heads else (self._newest[s] if self._newest[s] is not None else earliest))
                > earliest + self.tolerance_ns for s in STREAM_NAMES)
            if not (cannot_join or final or len(heads) == len(STREAM_NAMES)):
                return  # wait: a missing stream may still deliver a matching frame
            self._give_up(earliest, heads)

    def _emit(self) -> None:
        items = {s: q.popleft() for s, q in self._queues.items()}
        t_right, right = items["rgb_right"]
        correction = t_right - right.timestamp_ns
        group = SyncedFrame(images={s: f for s, (_, f) in items.items()},
                            timestamps_ns={s: t for s, (t, _) in items.items()}, correction_ns=correction)
        if self._lidar is None:
            self._on_lidar_decided(group, None)
        else:
            self._lidar.push_group(group)

    def _give_up(self, earliest: int, heads: dict[str, int]) -> None:
        members = {s: t for s, t in heads.items() if t - earliest <= self.group_window_ns}
        for s in members:
            self._queues[s].popleft()
        self.stats.discarded_frames += len(members)
        if max(members.values()) - earliest > self.tolerance_ns:
            self.stats.out_of_tolerance_groups += 1
        else:
            self.stats.incomplete_groups += 1
        self._given_up_until = earliest + self.group_window_ns

    def _on_lidar_decided(self, group: SyncedFrame, scan: LidarScan | None) -> None:
        self._ready.append(dataclasses.replace(group, lidar=scan))
        self.stats.emitted += 1
