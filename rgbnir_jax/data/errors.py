"""The error every reader raises for bad data, and the skip-and-count policy."""

from __future__ import annotations

import dataclasses
import logging

__all__ = ["DataError", "ErrorPolicy"]

log = logging.getLogger(__name__)


class DataError(ValueError):
    """Bad or missing data; the message names the file (and the frame where there is one)."""


@dataclasses.dataclass
class ErrorPolicy:
    """`on_error="raise"` re-raises `DataError`; `"skip"` counts it, logs it and lets the caller move on.

    `skipped` counts the skipped items and `errors` keeps their messages (the first 100).
    """

    on_error: str = "raise"
    skipped: int = 0
    errors: list = dataclasses.field(default_factory=list)

    def __post_init__(self):
        if self.on_error not in ("raise", "skip"):
            raise ValueError(f"on_error must be 'raise' or 'skip', got {self.on_error!r}")

    def handle(self, error: Exception) -> None:
        """Raise `error`, or record it when skipping."""
        if self.on_error == "raise":
            raise error
        self.skipped += 1
        if len(self.errors) < 100:
            self.errors.append(str(error))
        log.warning("skipped: %s", error)
