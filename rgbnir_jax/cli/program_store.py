"""Traced programs kept on disk, so that a command's second run skips JAX's tracing and lowering too.

JAX's persistent compilation cache (`compile_cache.py`) skips XLA's compilation, but it is keyed by the lowered
module: every run still traces the Python program and lowers it to StableHLO before it can look the module
up, which for the trainer's step or a RAFT-Stereo program is most of what a second run waits for.
`stored_jit(fun, name=..., static=...)` is `jax.jit(fun)` that, once `enable_program_store(folder)` was called
(the command lines do, beside the compilation cache), keeps each traced program as a `jax.export` artifact:

    <folder>/<name>-<digest>.jaxprog     the serialized StableHLO module and the argument / result structure

and calls it from there on the next run: deserializing it costs milliseconds, and its module is the one the
first run compiled, so the compilation cache finds that one as well.  Once compiled, the program's executable
is kept beside it, for this machine (`stored_program.py`), and a next run loads that instead of lowering the
module and asking the compilation cache.  The digest covers what makes the program:
`name`, `static` (the caller's description of everything the function closes over: model configuration,
iterations, precision, kernel set, a training config), the arguments' structure, shapes and dtypes, the source
of the `rgbnir_jax` and `acquisition` packages, the versions of jax, jaxlib, flax, optax and numpy, the
backend, the device count and `XLA_FLAGS`.  Anything else the function reads at trace time must be in `static`.

Without the store (the library's default, the tests', `--no-compile-cache`, `RGBNIR_COMPILE_CACHE=0`) and on
more than one device (an exported module carries its shardings), `stored_jit` is exactly `jax.jit`.  A
program that cannot be exported (or a file that cannot be read back) runs through `jax.jit` as before.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import pathlib
import threading
import warnings
from typing import Any, Callable, Sequence

import jax
from jax import export as jax_export

from rgbnir_jax.cli.stored_program import (EXECUTABLE_LOADED_EVENT, FORMAT, StoredLowered, StoredProgram,
                                           executable_path, keeps_executable, read_stored, write_stored)

__all__ = ["EXECUTABLE_LOADED_EVENT", "StoredFunction", "disable_program_store", "enable_program_store",
           "program_store_dir", "stored_jit", "stored_value"]

_PACKAGES = ("jax", "jaxlib", "flax", "optax", "numpy")
_STATE: dict[str, Any] = {"folder": None}


def enable_program_store(folder: str | os.PathLike) -> pathlib.Path | None:
    """Keep traced programs in `folder` from now on (created if needed); None if it cannot be created."""
    folder = pathlib.Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    _STATE["folder"] = folder
    return folder


def disable_program_store() -> None:
    """Back to plain `jax.jit` for programs traced from now on."""
    _STATE["folder"] = None


def program_store_dir() -> pathlib.Path | None:
    """The folder traced programs are kept in, or None when the store is off."""
    return _STATE["folder"]


@functools.lru_cache(maxsize=1)
def _code_digest() -> str:
    """What every stored program depends on besides its own key: this project's source and the libraries."""
    h = hashlib.sha256(f"format {FORMAT}".encode())
    root = pathlib.Path(__file__).resolve().parents[2]
    for package in ("rgbnir_jax", "acquisition"):
        for path in sorted((root / package).rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    for name in _PACKAGES:
        try:
            h.update(f"{name} {importlib.metadata.version(name)}".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{name} absent".encode())
    return h.hexdigest()


def _signature(leaves: Sequence[Any]) -> str:
    return ";".join(str(jax.typeof(x)) for x in leaves)


class StoredFunction:
    """`jax.jit(fun)` whose traced programs are kept in the program store (module doc); call it like the jitted
    function, or `.lower(*args).compile()` it (the compiled program takes the same arguments)."""

    def __init__(self, fun: Callable, *, name: str, static: str, donate_argnums: tuple[int, ...] = (),
                 compiler_options: dict | None = None, **jit_options):
        self.fun, self.name, self.static = fun, name, static
        self.donate_argnums, self.compiler_options = tuple(donate_argnums), compiler_options
        self.jitted = jax.jit(fun, donate_argnums=self.donate_argnums, compiler_options=compiler_options,
                              **jit_options)
        self._inner = jax.jit(fun, **jit_options)  # traced inside the exported program: only top-level options
        self._programs: dict[str, StoredProgram | None] = {}
        self._lock = threading.Lock()
        functools.update_wrapper(self, fun)

    def __call__(self, *args, **kwargs):
        program = self._program(args, kwargs)
        if program is None:
            return self.jitted(*args, **kwargs)
        leaves = jax.tree_util.tree_leaves((args, kwargs))
        return jax.tree_util.tree_unflatten(program.out_tree, program.compiled(leaves)(*leaves))

    def lower(self, *args, **kwargs):
        program = self._program(args, kwargs)
        if program is None:
            return self.jitted.lower(*args, **kwargs)
        return StoredLowered(program, jax.tree_util.tree_leaves((args, kwargs)))

    def __getattr__(self, attribute):  # the rest of the jitted function's interface (`_cache_size`, `trace`)
        return getattr(self.__dict__["jitted"], attribute)

    # -- the store ----------------------------------------------------------------------------------------

    def _program(self, args, kwargs) -> StoredProgram | None:
        folder = _STATE["folder"]
        if folder is None or jax.device_count() != 1:
            return None
        leaves, in_tree = jax.tree_util.tree_flatten((args, kwargs))
        if any(isinstance(x, jax.core.Tracer) for x in leaves):  # inside another jit, vmap or grad: jax.jit's work
            return None
        key = f"{in_tree}|{_signature(leaves)}"
        with self._lock:
            if key not in self._programs:
                self._programs[key] = self._load_or_export(folder, key, args, kwargs, in_tree, len(leaves))
            return self._programs[key]

    def _path(self, folder: pathlib.Path, key: str) -> pathlib.Path:
        h = hashlib.sha256("\n".join((_code_digest(), self.name, self.static, key, jax.default_backend(),
                                      os.environ.get("XLA_FLAGS", ""))).encode())
        return folder / f"{_safe(self.name)}-{h.hexdigest()[:24]}.jaxprog"

    def _load_or_export(self, folder, key, args, kwargs, in_tree, n_leaves):
        path = self._path(folder, key)
        stored = read_stored(path)
        if stored is None:
            stored = self._export(args, kwargs, in_tree)
            if stored is None:
                return None
            write_stored(path, stored)
        try:
            exported = jax_export.deserialize(stored["module"])
        except Exception:  # noqa: BLE001 -- an unreadable file: the plain jit, and the next run writes it again
            path.unlink(missing_ok=True)
            return None
        donated = _donated_leaves(args, self.donate_argnums)
        call = jax.jit(exported.call, donate_argnums=donated, compiler_options=self.compiler_options)
        keeps = keeps_executable(stored["module"])
        executable = executable_path(path, self.compiler_options) if keeps else None
        return StoredProgram(call, stored["out_tree"], executable)

    def _export(self, args, kwargs, in_tree) -> dict | None:
        out_box = []

        def flat(*leaves):
            a, k = jax.tree_util.tree_unflatten(in_tree, leaves)
            out = self._inner(*a, **k)
            flat_out, out_tree = jax.tree_util.tree_flatten(out)
            out_box.append(out_tree)
            return tuple(flat_out)

        leaves = jax.tree_util.tree_leaves((args, kwargs))
        try:
            exported = jax_export.export(jax.jit(flat))(*leaves)
            return {"format": FORMAT, "module": exported.serialize(), "out_tree": out_box[-1]}
        except ImportError as e:  # a missing serializer (flatbuffers) stores nothing at all: said once
            _warn_once(f"the program store is off: {e}; every run traces its programs again")
            return None
        except Exception:  # noqa: BLE001 -- not exportable (e.g. a host callback): the plain jit as before
            return None


@functools.lru_cache(maxsize=None)
def _warn_once(message: str) -> None:
    warnings.warn(message, RuntimeWarning, stacklevel=3)


def _donated_leaves(args: tuple, donate_argnums: tuple[int, ...]) -> tuple[int, ...]:
    """The flat indices of the leaves of the donated positional arguments (keyword arguments come last)."""
    out, start = [], 0
    for i, arg in enumerate(args):
        n = len(jax.tree_util.tree_leaves(arg))
        if i in donate_argnums:
            out.extend(range(start, start + n))
        start += n
    return tuple(out)


def stored_value(name: str, static: str, compute: Callable[[], Any]) -> Any:
    """`compute()`, kept in the program store when it is on (else computed every time): for picklable results
    of tracing that do not change between runs of the same code, such as a model's `jax.eval_shape(init)`.
    `static` must describe everything `compute` depends on; the key also covers the code digest."""
    folder = _STATE["folder"]
    if folder is None:
        return compute()
    h = hashlib.sha256("\n".join((_code_digest(), name, static)).encode()).hexdigest()[:24]
    path = folder / f"{_safe(name)}-{h}.value"
    stored = read_stored(path)
    if stored is not None and "value" in stored:
        return stored["value"]
    value = compute()
    write_stored(path, {"format": FORMAT, "value": value})
    return value


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:60]


def stored_jit(fun: Callable, *, name: str, static: str, donate_argnums: int | Sequence[int] = (),
               compiler_options: dict | None = None, **jit_options) -> StoredFunction:
    """`jax.jit(fun, donate_argnums=..., compiler_options=..., **jit_options)` whose traced programs are kept
    in the program store when it is on (module doc).  `name` names the files; `static` must describe everything
    `fun` closes over that changes the program (its configuration), as a string."""
    donate = (donate_argnums,) if isinstance(donate_argnums, int) else tuple(donate_argnums)
    return StoredFunction(fun, name=name, static=static, donate_argnums=donate, compiler_options=compiler_options,
                          **jit_options)
