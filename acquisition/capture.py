"""The capture loop: rig events -> synchroniser -> bounded queue -> storage writer thread.

`run_capture` drives any EventSource (the simulated rig, or the hardware drivers merged by `drivers.threaded`).
The writer runs in its own thread behind a bounded queue so a slow disk never stalls the streams; when the
queue is full the frame is dropped and counted (or, with `block_when_full`, the loop waits: the simulated rig
has no real time to keep).  A full disk, or a device fault (a camera destroyed or disconnected mid-capture, raised
by the source as DeviceFault), stops the capture cleanly with its message in `CaptureReport.stopped`; frames
already committed stay as they are.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from typing import Callable

from acquisition.storage import SequenceWriter
from acquisition.streams import DeviceFault, EventSource
from acquisition.sync import FrameSynchroniser, SyncedFrame, SyncStats


@dataclasses.dataclass
class CaptureReport:
    """How a capture went: frames stored, synchroniser counts, clock estimate (ns, ppm), why it stopped."""

    stored: int = 0
    synced: int = 0
    not_recorded: int = 0
    writer_queue_drops: int = 0
    sync: SyncStats = dataclasses.field(default_factory=SyncStats)
    offset_ns: int = 0
    delay_correction_ns: int = 0
    drift_ppm: float = 0.0
    fps: float = 0.0  # synchronised groups per second as processed (wall clock), not the trigger rate
    trigger_hz: float = 0.0  # the source's trigger rate when it declares one (0: unknown)
    elapsed_s: float = 0.0
    stopped: str = ""

    def as_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["sync"]["dropped_groups"] = self.sync.dropped_groups
        return out

    def status_line(self, recording: bool) -> str:
        """One line for a terminal: recording state, the rate groups are synchronised at (and the trigger rate
        when known), stored, dropped groups, camera offset."""
        s = self.sync
        trigger = f" (trigger {self.trigger_hz:g} Hz)" if self.trigger_hz else ""
        return (f"[{'REC' if recording else 'idle'}] synced {self.fps:5.1f} groups/s{trigger} | stored "
                f"{self.stored} | dropped "
                f"{s.dropped_groups} (incomplete {s.incomplete_groups}, >tol {s.out_of_tolerance_groups}, "
                f"no lidar {s.lidar_unpaired}, overflow {s.overflow_frames}) | offset R-L "
                f"{self.offset_ns / 1e6:+.3f} ms, drift {self.drift_ppm:+.1f} ppm, "
                f"correction {self.delay_correction_ns / 1e6:+.3f} ms")


class StorageWorker:
    """Writes SyncedFrames from a bounded queue in a thread; the first error stops it and is kept in `error`."""

    def __init__(self, writer: SequenceWriter, max_queue: int = 16):
        self.writer = writer
        self.error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=max_queue)
        self._thread = threading.Thread(target=self._run, name="storage-writer", daemon=True)
        self._thread.start()

    def submit(self, frame: SyncedFrame, block: bool) -> bool:
        """Queue a frame; False when the queue is full (non-blocking) or the writer has failed."""
        if self.error is not None:
            return False
        try:
            self._queue.put(frame, block=block, timeout=None)
        except queue.Full:
            return False
        return True

    def close(self) -> None:
        """Write what is queued (unless the writer failed), then stop the thread."""
        self._queue.put(None)
        self._thread.join()

    def _run(self) -> None:
        while True:
            frame = self._queue.get()
            if frame is None:
                return
            if self.error is None:
                try:
                    self.writer.write(frame)
                except BaseException as error:  # kept and reported by the capture loop
                    self.error = error


def run_capture(source: EventSource, synchroniser: FrameSynchroniser, writer: SequenceWriter | None,
                recording: Callable[[], bool] = lambda: True, stop: threading.Event | None = None,
                on_status: Callable[[CaptureReport], None] | None = None, status_every_s: float = 0.5,
                block_when_full: bool = True, max_queue: int = 16) -> CaptureReport:
    """Capture until the source ends, `stop` is set, a device fails or the disk fills up; returns the report."""
    report = CaptureReport(trigger_hz=float(getattr(getattr(source, "settings", None), "fps", 0.0) or 0.0))
    worker = StorageWorker(writer, max_queue) if writer is not None else None
    stop = stop or threading.Event()
    started = last_status = time.monotonic()
    recent: list[float] = []
    report.stopped = "source ended"

    def handle(frames: list[SyncedFrame]) -> None:
        for frame in frames:
            report.synced += 1
            recent.append(time.monotonic())
            if worker is None or not recording():
                report.not_recorded += 1
            elif not worker.submit(frame, block=block_when_full):
                report.writer_queue_drops += 1

    def refresh() -> None:
        now = time.monotonic()
        del recent[:max(0, len(recent) - 20)]
        report.fps = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 1 and recent[-1] > recent[0] else 0.0
        report.stored = writer.frames_written if writer is not None else 0
        report.sync = dataclasses.replace(synchroniser.stats)
        est = synchroniser.estimator
        report.offset_ns, report.delay_correction_ns, report.drift_ppm = est.offset_ns, est.delay_correction_ns, est.drift_ppm
        report.elapsed_s = now - started

    try:
        for event in source.events():
            handle(synchroniser.push(event))
            if worker is not None and worker.error is not None:
                break
            if stop.is_set():
                report.stopped = "stopped"
                break
            if on_status is not None and time.monotonic() - last_status >= status_every_s:
                last_status = time.monotonic()
                refresh()
                on_status(report)
        else:
            handle(synchroniser.flush())
    except KeyboardInterrupt:
        report.stopped = "interrupted"
    except DeviceFault as fault:
        handle(synchroniser.flush())  # complete groups still waiting (e.g. for LiDAR) are kept
        report.stopped = f"error: device fault: {fault}"
    finally:
        source.close()
        if worker is not None:
            worker.close()
    if worker is not None and worker.error is not None:
        error = worker.error
        report.stopped = f"error: {error}"
        if not isinstance(error, OSError):
            raise error
    refresh()
    return report
