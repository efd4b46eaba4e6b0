"""Estimating the clock offset (and drift) of the right camera against the left one.

Each prism camera stamps its RGB and NIR frames with its own clock; the two cameras' clocks differ by an offset
that drifts slowly (tens of ppm without PTP).  Frames of the same trigger from the two cameras are paired loosely
(within `gate_ns`, much wider than the 1 ms grouping tolerance, narrower than half the frame period), and a robust
line offset(t) = a + b (t - t_ref) is fitted over the last `window` pairs.  The correction to apply to the right
camera's timestamps (or to program as its trigger delay) is minus that offset.
"""

from __future__ import annotations

import collections

import numpy as np

from acquisition.streams import STREAM_NAMES, camera_of

_NS_PER_S = 1_000_000_000


class ClockOffsetEstimator:
    """Right-minus-left camera clock offset in ns, from timestamps observed on the four streams."""

    def __init__(self, gate_ns: int = 20_000_000, window: int = 256, min_pairs: int = 4,
                 initial_offset_ns: int = 0, min_drift_span_ns: int = 5 * _NS_PER_S):
        if gate_ns <= 0:
            raise ValueError(f"gate_ns must be positive, got {gate_ns}")
        if window < 2:
            raise ValueError(f"window must be at least 2, got {window}")
        if min_pairs < 1:
            raise ValueError(f"min_pairs must be at least 1, got {min_pairs}")
        self.gate_ns = int(gate_ns)
        self.min_pairs = int(min_pairs)
        self.min_drift_span_ns = int(min_drift_span_ns)
        self._pairs: collections.deque[tuple[int, int]] = collections.deque(maxlen=window)
        # Per modality and camera, recent timestamps still waiting for their partner (bounded).
        self._unpaired = {(m, c): collections.deque(maxlen=8) for m in ("rgb", "nir") for c in ("left", "right")}
        self._offset_ns = float(initial_offset_ns)
        self._slope = 0.0
        self._t_ref = 0
        self._latest_ns = 0

    @property
    def pair_count(self) -> int:
        """How many left/right pairs the current estimate rests on (at most `window`)."""
        return len(self._pairs)

    @property
    def ready(self) -> bool:
        return len(self._pairs) >= self.min_pairs

    def offset_at(self, timestamp_ns: int) -> int:
        """Predicted right-minus-left offset (ns) at a left-clock time."""
        return int(round(self._offset_ns + self._slope * (timestamp_ns - self._t_ref)))

    @property
    def offset_ns(self) -> int:
        """The offset at the newest time seen (ns)."""
        return self.offset_at(self._latest_ns)

    @property
    def delay_correction_ns(self) -> int:
        """What to add to the right camera's timestamps (or its trigger delay) to align it with the left (ns)."""
        return -self.offset_ns

    @property
    def drift_ppm(self) -> float:
        """Rate of change of the offset, in parts per million (ns of offset per ms of time)."""
        return self._slope * 1e6

    def observe(self, stream: str, timestamp_ns: int) -> None:
        """Feed one frame's device timestamp (ns) from stream `stream`; order between streams does not matter."""
        camera = camera_of(stream)
        modality = stream.split("_", 1)[0]
        timestamp_ns = int(timestamp_ns)
        self._latest_ns = max(self._latest_ns, timestamp_ns)
        other = self._unpaired[(modality, "right" if camera == "left" else "left")]
        best, best_error = None, None
        for candidate in other:
            left, right = (timestamp_ns, candidate) if camera == "left" else (candidate, timestamp_ns)
            error = abs(right - left - self.offset_at(left))
            if error < self.gate_ns and (best_error is None or error < best_error):
                best, best_error = candidate, error
        if best is None:
            self._unpaired[(modality, camera)].append(timestamp_ns)
            return
        other.remove(best)
        left, right = (timestamp_ns, best) if camera == "left" else (best, timestamp_ns)
        self._pairs.append((left, right - left))
        self._refit()

    def _refit(self) -> None:
        if len(self._pairs) < self.min_pairs:
            return
        times = np.array([p[0] for p in self._pairs], dtype=np.int64)
        offsets = np.array([p[1] for p in self._pairs], dtype=np.float64)
        t_ref = int(times[-1])
        dt = (times - t_ref).astype(np.float64)
        keep = np.ones(len(times), dtype=bool)
        fit_slope = (times.max() - times.min()) >= self.min_drift_span_ns and len(times) >= 8
        for _ in range(2):  # fit, reject beyond 3 robust sigmas, refit
            if fit_slope:
                slope, intercept = np.polyfit(dt[keep], offsets[keep], 1)
            else:
                slope, intercept = 0.0, float(np.median(offsets[keep]))
            residual = offsets - (intercept + slope * dt)
            sigma = max(1.4826 * float(np.median(np.abs(residual[keep]))), 1_000.0)
            new_keep = np.abs(residual) <= 3.0 * sigma
            if new_keep.sum() < self.min_pairs or np.array_equal(new_keep, keep):
                break
            keep = new_keep
        self._offset_ns, self._slope, self._t_ref = float(intercept), float(slope), t_ref
