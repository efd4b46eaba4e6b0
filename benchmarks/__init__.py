"""Benchmarks of the library: `python -m benchmarks` and `python -m benchmarks.warm_start`, run from the
repository root (this folder sits beside the package and is not installed with it; see `__main__`).

They time the library through its public names and never use the command lines' persistent compilation cache
(`rgbnir_jax/cli/compile_cache.py`): the compile column measures compilation.  Results, profiles and what was
tried: docs/performance.md.
"""
