"""Merging live streams into one event source: a reader thread per stream feeding one bounded queue.

A full queue drops the newest event and counts it (a slow consumer must not stall the drivers' buffers).
"""

from __future__ import annotations

import queue
import threading
from typing import Iterator, Sequence

from acquisition.streams import Event, ImageStream, LidarStream


class ThreadedSource:
    """EventSource over live ImageStreams and a LidarStream; `triggers` stops after that many rgb_left frames."""

    def __init__(self, images: Sequence[ImageStream], lidar: LidarStream | None, max_queue: int = 64,
                 triggers: int | None = None, poll_s: float = 0.1):
        if max_queue < 1:
            raise ValueError(f"max_queue must be at least 1, got {max_queue}")
        self._streams = list(images) + ([lidar] if lidar is not None else [])
        self._queue: queue.Queue = queue.Queue(maxsize=max_queue)
        self._stop = threading.Event()
        self._poll_s = poll_s
        self.triggers = triggers
        self.dropped = 0

    def _reader(self, stream) -> None:
        while not self._stop.is_set():
            event = stream.read(self._poll_s)
            if event is None:
                continue
            try:
                self._queue.put_nowait(event)
            except queue.Full:
                self.dropped += 1

    def events(self) -> Iterator[Event]:
        for stream in self._streams:
            stream.start()
        threads = [threading.Thread(target=self._reader, args=(s,), daemon=True) for s in self._streams]
        for thread in threads:
            thread.start()
        seen = 0
        try:
            while not self._stop.is_set():
                try:
                    event = self._queue.get(timeout=self._poll_s)
                except queue.Empty:
                    continue
                yield event
                seen += getattr(event, "stream", None) == "rgb_left"
                if self.triggers is not None and seen >= self.triggers:
                    return
        finally:
            self.close()

    def close(self) -> None:
        if not self._stop.is_set():
            self._stop.set()
            for stream in self._streams:
                stream.stop()
