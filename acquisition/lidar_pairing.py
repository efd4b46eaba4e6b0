"""Pairing each synchronised image group with the LiDAR scan nearest in time, within a bound.

Scans arrive late (a scan is complete only after its rotation), so groups wait in a bounded queue.  A group is
decided once a scan at or after its time has arrived (no later scan can be nearer), or when the queue is full
(then with the scans at hand).  LiDAR times are taken to be on the left camera's clock (PTP or host-synchronised).
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Callable

from acquisition.streams import LidarScan


@dataclasses.dataclass
class LidarPairingStats:
    """Counts of the pairing step: groups paired, groups with no scan within the bound, scans received."""

    paired: int = 0
    unpaired: int = 0
    scans_in: int = 0
    scans_out_of_order: int = 0


class LidarPairer:
    """Attach the nearest LidarScan within `bound_ns` to each group; `time_of(group)` gives its time in ns.

    Groups with no scan within the bound are dropped (counted in `stats.unpaired`) when `require` is true, else
    passed on with no scan.  `decided` receives (group, scan or None) in input order.
    """

    def __init__(self, time_of: Callable[[object], int], decided: Callable[[object, LidarScan | None], None],
                 bound_ns: int = 50_000_000, max_pending: int = 16, max_scans: int = 8, require: bool = True):
        if bound_ns <= 0:
            raise ValueError(f"bound_ns must be positive, got {bound_ns}")
        if max_pending < 1:
            raise ValueError(f"max_pending must be at least 1, got {max_pending}")
        if max_scans < 2:
            raise ValueError(f"max_scans must be at least 2, got {max_scans}")
        self.bound_ns = int(bound_ns)
        self.require = require
        self.max_pending = int(max_pending)
        self._time_of = time_of
        self._decided = decided
        self._pending: collections.deque = collections.deque()
        self._scans: collections.deque[LidarScan] = collections.deque(maxlen=max_scans)
        self.stats = LidarPairingStats()

    @property
    def pending(self) -> int:
        return len(self._pending)

    def push_scan(self, scan: LidarScan) -> None:
        self.stats.scans_in += 1
        if self._scans and scan.timestamp_ns <= self._scans[-1].timestamp_ns:
            self.stats.scans_out_of_order += 1
            return
        self._scans.append(scan)
        self._decide_ready()

    def push_group(self, group) -> None:
        self._pending.append(group)
        while len(self._pending) > self.max_pending:  # bounded: a stalled LiDAR cannot grow memory
            self._decide(self._pending.popleft())
        self._decide_ready()

    def flush(self) -> None:
        """Decide every waiting group with the scans at hand (end of capture)."""
        while self._pending:
            self._decide(self._pending.popleft())

    def _decide_ready(self) -> None:
        while self._pending and self._scans and self._scans[-1].timestamp_ns >= self._time_of(self._pending[0]):
            self._decide(self._pending.popleft())

    def _decide(self, group) -> None:
        t = self._time_of(group)
        nearest = min(self._scans, key=lambda s: abs(s.timestamp_ns - t), default=None)
        if nearest is not None and abs(nearest.timestamp_ns - t) <= self.bound_ns:
            self.stats.paired += 1
            self._decided(group, nearest)
        else:
            self.stats.unpaired += 1
            if not self.require:
                self._decided(group, None)
