"""The one atomic file write: a file holds its old contents or its new ones, never part of either.

`write_atomically(path, data)` writes `data` to a hidden temporary file beside `path`, syncs it to disk and
renames it over `path` (`os.replace`, atomic within one folder); a write that fails removes its temporary and
leaves `path` as it was.  It depends on nothing of the project, so every layer may use it.
"""

from __future__ import annotations

import os
import pathlib
import threading
from typing import Callable

__all__ = ["temporary_beside", "write_atomically"]


def temporary_beside(path: str | os.PathLike) -> pathlib.Path:
    """`.<name>.tmp-<pid>-<thread>` beside `path`: a name no other process or thread writes at the same time."""
    path = pathlib.Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{threading.get_ident()}")


def write_atomically(path: str | os.PathLike, data: bytes | str | Callable[[pathlib.Path], None], *,
                     temp: str | os.PathLike | None = None) -> pathlib.Path:
    """`data` in `path` by way of `temp` (default `temporary_beside(path)`, which must lie in `path`'s folder),
    synced and renamed over it; returns `path`.  `data`: bytes, text (written as UTF-8), or a function that
    writes the file it is given (a library's own writer).  On any failure the temporary is removed and the
    error raised, `path` untouched."""
    path = pathlib.Path(path)
    temp = temporary_beside(path) if temp is None else pathlib.Path(temp)
    try:
        if callable(data):
            data(temp)
        else:
            temp.write_bytes(data.encode() if isinstance(data, str) else bytes(data))
        fd = os.open(temp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(temp, path)
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
    return path
