"""Compilation cache entries checked before XLA loads them: a damaged file is compiled again, never run.

JAX's persistent cache stores each program as `<key>-cache`, the compressed bytes of an XLA executable with no
checksum: a flipped byte can deserialize into machine code that kills every process that reads it.  `install()`
wraps the process's cache so that every entry written gets a sidecar `<key>-cache.sha256` (its SHA-256, hex,
written by `atomic.write_atomically`) and an entry is handed to XLA only when its bytes match it; one that does
not (damaged, truncated, written without a sidecar by another JAX program) is a cache miss, compiled and
written again.  A mismatch is said once per process.  The entries stay in JAX's own format.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import sys

from jax._src import compilation_cache as _jax_cache  # the process's cache object: no public hook for it

from rgbnir_jax.files.atomic import write_atomically

__all__ = ["CheckedCache", "SIDECAR_SUFFIX", "install"]

SIDECAR_SUFFIX = ".sha256"
_ENTRY_SUFFIX = "-cache"  # jax._src.lru_cache's file name: <key>-cache


def _digest(value: bytes) -> str:
    return hashlib.sha256(value).hexdigest()


class CheckedCache:
    """JAX's cache (`get(key) -> bytes | None`, `put(key, bytes)`) with each entry checked by its sidecar."""

    def __init__(self, base, folder: str | os.PathLike):
        self._base = base
        self.folder = pathlib.Path(folder)
        self.damaged: list[str] = []  # keys whose entry did not match its sidecar, in this process

    @property
    def _path(self):  # what JAX logs of its cache (reset_cache)
        return getattr(self._base, "_path", self.folder)

    def _sidecar(self, key: str) -> pathlib.Path:
        return self.folder / f"{key}{_ENTRY_SUFFIX}{SIDECAR_SUFFIX}"

    def get(self, key: str) -> bytes | None:
        value = self._base.get(key)
        if value is None:
            return None
        try:
            want = self._sidecar(key).read_text(encoding="ascii", errors="replace").strip()
        except OSError:  # no sidecar: an entry this process cannot vouch for
            return None
        if want != _digest(value):
            if not self.damaged:
                print(f"note: a damaged compilation cache entry in {self.folder} ({key[:48]}...) is compiled "
                      "again", file=sys.stderr)
            self.damaged.append(key)
            return None
        return value

    def put(self, key: str, value: bytes) -> None:
        entry, sidecar = self.folder / f"{key}{_ENTRY_SUFFIX}", self._sidecar(key)
        try:
            # JAX's own put (its size limit, if set, evicts) skips a key whose file exists: a rejected entry
            # goes first, and its sidecar before it, so that a reader meanwhile sees a plain miss
            sidecar.unlink(missing_ok=True)
            entry.unlink(missing_ok=True)
            self._base.put(key, value)
            if entry.exists():
                write_atomically(sidecar, _digest(value))
        except OSError:  # a full or read-only disk: the program ran, only its entry is not kept
            return

    def clear(self) -> None:
        getattr(self._base, "clear", lambda: None)()


def install() -> CheckedCache | None:
    """Wrap the process's persistent compilation cache (initialised now if not yet) in a `CheckedCache`; the
    wrapper, or None when JAX has no file cache to wrap (off, or a jax whose internals differ)."""
    try:
        _jax_cache._initialize_cache()
        base = _jax_cache._cache
    except AttributeError:
        return None
    if base is None:
        return None
    if isinstance(base, CheckedCache):
        return base
    folder = getattr(base, "path", None) or getattr(getattr(base, "_base_cache", None), "path", None)
    if folder is None:
        return None
    checked = CheckedCache(base, folder)
    _jax_cache._cache = checked
    return checked
