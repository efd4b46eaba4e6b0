"""Interactive capture: one key starts and stops recording, another quits, while a status line refreshes.

Keys (no Enter needed on a terminal; piped input works too): `r` or space toggles recording, `q` quits.
The status line (groups synchronised per second and the trigger rate, stored, dropped, camera offset) is redrawn in place on stderr.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading

RECORD_KEYS = ("r", " ")
QUIT_KEYS = ("q", "\x03")


class KeyControl:
    """Recording state driven by key presses read from a file descriptor in a background thread."""

    def __init__(self, fd: int, recording: bool = False):
        self.fd = fd
        self.stop = threading.Event()
        self._recording = recording
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, name="keys", daemon=True)

    def recording(self) -> bool:
        with self._lock:
            return self._recording

    def press(self, key: str) -> None:
        """Act on one key (also used by tests)."""
        if key in RECORD_KEYS:
            with self._lock:
                self._recording = not self._recording
        elif key in QUIT_KEYS:
            self.stop.set()

    def start(self) -> "KeyControl":
        self._thread.start()
        return self

    def _read(self) -> None:
        while not self.stop.is_set():
            try:
                data = os.read(self.fd, 1)
            except OSError:
                return
            if not data:  # end of input: keep the current state
                return
            self.press(data.decode(errors="ignore").lower())


@contextlib.contextmanager
def raw_keys(stream=None):
    """Put a terminal in cbreak mode (single keys, no echo) for the duration; a no-op for pipes and files."""
    stream = stream or sys.stdin
    fd = stream.fileno()
    if not os.isatty(fd):
        yield fd
        return
    import termios
    import tty

    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield fd
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def print_status(line: str, out=None) -> None:
    """Redraw the status line in place."""
    out = out or sys.stderr
    out.write("\r\x1b[2K" + line)
    out.flush()
