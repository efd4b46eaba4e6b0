"""The measuring helpers every benchmark module shares.

A benchmark module (`benchmarks/<area>.py`) exposes `benchmarks(*, quick: bool) -> list[Case]`;
`python -m benchmarks` runs them all and prints one table.  Compile time is measured apart from the
steady-state latency (median of `repeats` runs after compilation); peak memory is the process's peak
resident set on CPU and the device's peak bytes in use on an accelerator.
"""

from __future__ import annotations

import dataclasses
import resource
import statistics
import time
from typing import Any, Callable

import jax


@dataclasses.dataclass
class Case:
    """One thing to time.

    `setup()` returns `(fn, args)`; `fn(*args)` is timed, with its outputs blocked on.  When `fn` is a
    `jax.jit`-ed function its compilation is timed separately through `fn.lower(*args).compile()` and the
    compiled executable's cost analysis gives the FLOP count (XLA counts a loop body once; `flops` can
    supply the true count).  `units` names what one call produces (for
    example "frames") and `units_per_call` how many, for a throughput column.
    """

    name: str
    setup: Callable[[], tuple[Callable[..., Any], tuple[Any, ...]]]
    repeats: int = 3
    units: str | None = None
    units_per_call: float = 1.0
    reference_s: float | None = None
    note: str = ""
    flops: Callable[[], float] | None = None  # overrides the cost analysis (e.g. to count scan iterations)


def _block(out):
    return jax.block_until_ready(out)


def peak_memory_mb() -> float:
    """Peak memory so far in MiB: the device's peak bytes in use where it says, else this process's max RSS."""
    device = jax.devices()[0]
    try:
        stats = device.memory_stats()
    except Exception:  # noqa: BLE001 -- backends without memory stats
        stats = None
    if stats and "peak_bytes_in_use" in stats:
        return stats["peak_bytes_in_use"] / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def compiled_flops(fn, *args) -> float:
    """FLOPs of one call of a jitted `fn` by XLA's cost analysis (loop bodies counted once)."""
    cost = fn.lower(*args).compile().cost_analysis()
    if isinstance(cost, (list, tuple)):
        cost = cost[0]
    return float(cost.get("flops", 0.0))


def run_case(case: Case) -> dict[str, Any]:
    """Measure one case: compile seconds, median seconds, GFLOP/s where XLA reports FLOPs, peak memory."""
    fn, args = case.setup()
    compile_s = None
    flops = None
    timed = fn
    if hasattr(fn, "lower"):
        start = time.perf_counter()
        compiled = fn.lower(*args).compile()
        compile_s = time.perf_counter() - start
        timed = compiled
        try:
            cost = compiled.cost_analysis()
            if isinstance(cost, (list, tuple)):
                cost = cost[0] if cost else None
            flops = float(cost.get("flops", 0.0)) if cost else None
        except Exception:  # noqa: BLE001 -- cost analysis is best effort
            flops = None
    if case.flops is not None:
        flops = case.flops()
    _block(timed(*args))  # warm-up
    times = []
    for _ in range(case.repeats):
        start = time.perf_counter()
        _block(timed(*args))
        times.append(time.perf_counter() - start)
    median = statistics.median(times)
    row = {
        "name": case.name,
        "compile_s": compile_s,
        "median_s": median,
        "min_s": min(times),
        "runs": case.repeats,
        "gflops_per_s": (flops / median / 1e9) if flops else None,
        "peak_mem_mb": peak_memory_mb(),
        "note": case.note,
    }
    if case.units:
        row["throughput"] = f"{case.units_per_call / median:.2f} {case.units}/s"
    if case.reference_s:
        row["vs_reference"] = median / case.reference_s
    return row
