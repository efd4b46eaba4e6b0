"""Compile once: JAX's persistent compilation cache for the command lines.

`train.py`, `eval.py` and `rgbnir-stereo` call `setup_command_line(enabled)` before anything compiles; XLA's
programs are then kept in `cache_dir()` (`$XDG_CACHE_HOME/rgbnir-jax/xla`, else `~/.cache/rgbnir-jax/xla`), so a
second run with the same shapes, configuration, versions, flags and machine loads them instead of compiling.
JAX's key is the lowered program with the backend, devices, CPU features and compiler options, so a folder
shared by machines or settings never hands one another's program; each entry is checked against its checksum
before XLA loads it (`checked_cache.py`).  `RGBNIR_COMPILE_CACHE=0` or `--no-compile-cache` turns it off; a
folder given to JAX itself (`JAX_COMPILATION_CACHE_DIR`, `jax.config`) is used as it is.  The folder is not
bounded in size: delete it to reclaim the space.  The benchmarks never call this: they measure compilation.
"""

from __future__ import annotations

import os
import pathlib
import sys

import jax
from jax.experimental.compilation_cache import compilation_cache

from rgbnir_jax.cli import checked_cache
from rgbnir_jax.compile_progress import announce_slow_compiles

__all__ = ["CACHE_ENV", "FLAG_HELP", "MIN_COMPILE_TIME_S", "cache_dir", "enable_compile_cache", "setup_command_line"]

CACHE_ENV = "RGBNIR_COMPILE_CACHE"
# programs that compile faster than this are not written (reading one costs about half of compiling those above)
MIN_COMPILE_TIME_S = 0.02
FLAG_HELP = ("do not keep compiled programs in the persistent compilation cache ($XDG_CACHE_HOME/rgbnir-jax/xla, "
             "else ~/.cache/rgbnir-jax/xla); also RGBNIR_COMPILE_CACHE=0")


def cache_dir() -> pathlib.Path:
    """The command lines' compilation cache: `$XDG_CACHE_HOME/rgbnir-jax/xla`, else `~/.cache/rgbnir-jax/xla`."""
    base = os.environ.get("XDG_CACHE_HOME") or str(pathlib.Path.home() / ".cache")
    return pathlib.Path(base) / "rgbnir-jax" / "xla"


def enable_compile_cache(enabled: bool = True) -> pathlib.Path | None:
    """Keep compiled programs in `cache_dir()` from now on (what compiles after the call); the folder used, or
    None when turned off (`enabled=False`, `RGBNIR_COMPILE_CACHE=0`) or unusable.  A folder JAX was given is kept."""
    if not enabled or os.environ.get(CACHE_ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    given = jax.config.jax_compilation_cache_dir
    if given:
        return pathlib.Path(given)
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:  # a read-only home: compile as before
        print(f"note: no compilation cache ({folder}: {error.strerror})", file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)  # no size floor (a local disk)
    compilation_cache.reset_cache()
    return folder


def setup_command_line(enabled: bool = True) -> pathlib.Path | None:
    """What a command line calls before it compiles anything: the persistent compilation cache
    (`enable_compile_cache(enabled)`: the folder, or None when off), its entries checked before they load
    (`checked_cache.install`), and the `compiling ...` lines."""
    announce_slow_compiles()
    folder = enable_compile_cache(enabled)
    if folder is not None:
        checked_cache.install()
    return folder
