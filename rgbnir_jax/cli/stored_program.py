"""One stored program's files: its executable kept per machine, and the atomic pickles both files are.

`program_store.StoredFunction` exports a traced program to `<name>-<digest>.jaxprog`; `StoredProgram` is that
program for one argument signature, and keeps its compiled executable beside it
(`jax.experimental.serialize_executable`):

    <folder>/<name>-<digest>-<machine>.jaxexe

keyed also by the CPU (its model and feature flags: XLA compiles for the host's instructions) and the compiler
options, so a next run on the same machine neither lowers the module again nor looks it up in the compilation
cache.  Lowering a stored module is also where JAX sets up LAPACK for its CPU calls (which imports scipy), so
a module that calls LAPACK keeps no executable (`keeps_executable`).
"""

from __future__ import annotations

import functools
import hashlib
import os
import pathlib
import pickle
import platform
import tempfile
import threading
from typing import Any, Callable, Sequence

import jax
import jax.monitoring
from jax.experimental import serialize_executable

__all__ = ["EXECUTABLE_LOADED_EVENT", "FORMAT", "StoredLowered", "StoredProgram", "executable_path",
           "keeps_executable", "read_stored", "write_stored"]

# The event a stored executable's loading records (jax.monitoring), so that `compile_cache.announce_compile`
# says "loaded" for it, as for the compilation cache's hits.
EXECUTABLE_LOADED_EVENT = "/rgbnir_jax/program_store/executable_loaded"
FORMAT = 1  # the files' layout; a change makes older files unreadable (and they are written again)


def keeps_executable(serialized_module: bytes) -> bool:
    """Whether a program's executable may be kept: not when its module calls LAPACK, whose set-up JAX does
    while lowering (as `jax.export`'s own lowering does, `_ensure_backends_initialized`)."""
    return b"lapack_" not in serialized_module


def executable_path(program_path: pathlib.Path, compiler_options: dict | None) -> pathlib.Path:
    """Where the executable of the program in `program_path` is kept for this machine and these options."""
    options = repr(sorted((compiler_options or {}).items()))
    h = hashlib.sha256("\n".join((program_path.name, _machine(), options)).encode()).hexdigest()[:12]
    return program_path.with_name(f"{program_path.stem}-{h}.jaxexe")


class StoredProgram:
    """A stored program for one argument signature: the call of its exported module (`jax.jit` of
    `Exported.call`, with the donation and compiler options), its result structure, and its executable, read
    from `executable_path` when there is one and compiled (from the compilation cache, if it has it) and kept
    there otherwise; no path: compiled every run."""

    def __init__(self, call: Callable, out_tree, executable_path: pathlib.Path | None):
        self.call, self.out_tree, self.executable_path = call, out_tree, executable_path
        self._compiled = None
        self._lock = threading.Lock()

    def compiled(self, leaves: Sequence[Any]) -> Callable:
        """The executable, taking the flat argument leaves (those given here fix nothing but its compilation)."""
        with self._lock:
            if self._compiled is None:
                self._compiled = self._load_executable() or self._compile(leaves)
            return self._compiled

    def _load_executable(self):
        if self.executable_path is None:
            return None
        stored = read_stored(self.executable_path)
        if stored is None or "executable" not in stored:
            return None
        try:
            compiled = serialize_executable.deserialize_and_load(stored["executable"], stored["in_tree"],
                                                                 stored["out_tree"])
        except Exception:  # noqa: BLE001 -- unreadable for this jaxlib or machine: compiled again, kept again
            self.executable_path.unlink(missing_ok=True)
            return None
        jax.monitoring.record_event(EXECUTABLE_LOADED_EVENT)
        return compiled

    def _compile(self, leaves: Sequence[Any]):
        compiled = self.call.lower(*leaves).compile()
        if self.executable_path is not None:
            try:
                payload, in_tree, out_tree = serialize_executable.serialize(compiled)
            except Exception:  # noqa: BLE001 -- this backend does not serialize executables: not kept
                return compiled
            write_stored(self.executable_path, {"format": FORMAT, "executable": payload, "in_tree": in_tree,
                                          "out_tree": out_tree})
        return compiled


class StoredLowered:
    """A stored program lowered for one argument structure: `.compile()` gives a callable taking the original
    (unflattened) arguments, from the stored executable where there is one (nothing is lowered then); the
    other attributes (`as_text`, `cost_analysis`, ...) are the lowered module's, lowered when first asked."""

    def __init__(self, program: StoredProgram, leaves: Sequence[Any]):
        self.program, self.leaves, self._lowered = program, leaves, None

    @property
    def lowered(self):
        if self._lowered is None:
            self._lowered = self.program.call.lower(*self.leaves)
        return self._lowered

    def compile(self, *args, **kwargs):
        compiled = self.lowered.compile(*args, **kwargs) if args or kwargs else self.program.compiled(self.leaves)
        return _StoredCompiled(compiled, self.program.out_tree)

    def __getattr__(self, attribute):
        return getattr(self.lowered, attribute)


class _StoredCompiled:
    def __init__(self, compiled, out_tree):
        self.compiled, self.out_tree = compiled, out_tree

    def __call__(self, *args, **kwargs):
        return jax.tree_util.tree_unflatten(self.out_tree,
                                            self.compiled(*jax.tree_util.tree_leaves((args, kwargs))))

    def __getattr__(self, attribute):  # memory_analysis, cost_analysis, as_text, ...
        return getattr(self.__dict__["compiled"], attribute)


@functools.lru_cache(maxsize=1)
def _machine() -> str:
    """What XLA compiles the CPU's code for, as a short digest: the first processor's model and feature flags
    (/proc/cpuinfo: x86's `flags`, Arm's `Features`), else the platform's description."""
    try:
        text = pathlib.Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        text = ""
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip() and fields:  # the first processor's block ends
            break
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    described = [fields.get(k, "") for k in ("vendor_id", "cpu family", "model", "model name", "flags",
                                              "CPU implementer", "CPU part", "Features")]
    return hashlib.sha256("\n".join((platform.machine(), platform.processor(), *described)).encode()).hexdigest()[:16]


def read_stored(path: pathlib.Path) -> dict | None:
    try:
        with open(path, "rb") as f:
            stored = pickle.load(f)
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 -- truncated, another format, unpicklable classes: export again
        return None
    return stored if isinstance(stored, dict) and stored.get("format") == FORMAT else None


def write_stored(path: pathlib.Path, stored: dict) -> None:
    """Atomically (a reader sees the whole file or none); a full disk or a read-only folder is not an error."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=path.suffix)
        with os.fdopen(fd, "wb") as f:
            pickle.dump(stored, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except (OSError, pickle.PicklingError, TypeError, AttributeError):  # unpicklable: not kept
        try:
            os.unlink(tmp)
        except (OSError, UnboundLocalError):
            pass
