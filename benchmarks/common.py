"""The measuring helpers every benchmark module shares.

A benchmark module (`benchmarks/<area>.py`) exposes `benchmarks(*, quick: bool) -> list[Case]`;
`python -m benchmarks` runs them all and prints one table.  Compile time is measured apart from the
steady-state latency (median of `repeats` runs after compilation); peak memory is the process's peak
resident set on CPU and the device's peak bytes in use on an accelerator.  A case with a `Reference` times
that PyTorch reference in the same run, on the same inputs, in its own process: a warm-up call each, then
one call of ours and one of the reference's in turn, `repeats` times; `vs_reference` is our median over the
reference's.
"""

from __future__ import annotations

import dataclasses
import os
import resource
import statistics
import time
from typing import Any, Callable

import jax

from benchmarks.reference_process import ReferenceFailed, ReferenceProcess


@dataclasses.dataclass(frozen=True)
class Reference:
    """A PyTorch reference of a case: `benchmarks.reference_process.SETUPS[setup](**kwargs)` builds the callable
    timed beside the case (kwargs are JSON: the clone's path, the reference's arguments, sizes, iterations and
    `dtype`); `note` names it in the table."""

    setup: str
    kwargs: dict[str, Any]
    note: str


@dataclasses.dataclass
class Case:
    """One thing to time.

    `setup()` returns `(fn, args)`; `fn(*args)` is timed, with its outputs blocked on.  When `fn` is a
    `jax.jit`-ed function its compilation is timed separately through `fn.lower(*args).compile()` and the
    compiled executable's cost analysis gives the FLOP count (XLA counts a loop body once; `flops` can
    supply the true count).  `units` names what one call produces (for
    example "frames") and `units_per_call` how many, for a throughput column.  `reference`: the PyTorch
    reference timed beside it (None: no `vs ref` for this case).
    """

    name: str
    setup: Callable[[], tuple[Callable[..., Any], tuple[Any, ...]]]
    repeats: int = 3
    units: str | None = None
    units_per_call: float = 1.0
    reference: Reference | None = None
    note: str = ""
    flops: Callable[[], float] | None = None  # overrides the cost analysis (e.g. to count scan iterations)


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


def _flops(compiled) -> float | None:
    """FLOPs of one call of a compiled program by XLA's cost analysis (loop bodies counted once)."""
    try:
        cost = compiled.cost_analysis()
    except Exception:  # noqa: BLE001 -- cost analysis is best effort
        return None
    cost = cost[0] if isinstance(cost, (list, tuple)) and cost else cost
    return float(cost.get("flops", 0.0)) if cost else None


def compiled_flops(fn, *args) -> float:
    """FLOPs of one call of a jitted `fn` by XLA's cost analysis (loop bodies counted once)."""
    return _flops(fn.lower(*args).compile()) or 0.0


def _time_once(fn, args) -> float:
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - start


def run_case(case: Case) -> dict[str, Any]:
    """Measure one case: compile seconds, median seconds, GFLOP/s where XLA reports FLOPs, peak memory; with
    a reference, its median, smallest and peak memory beside ours and `vs_reference` = our median / its median
    (or `reference_error` when it could not run)."""
    fn, args = case.setup()
    timed, compile_s, flops = fn, None, None
    if hasattr(fn, "lower"):
        start = time.perf_counter()
        timed = fn.lower(*args).compile()
        compile_s = time.perf_counter() - start
        flops = _flops(timed)
    if case.flops is not None:
        flops = case.flops()
    reference, reference_error, reference_times, reference_peak, times = None, None, [], None, []
    if case.reference is not None:
        try:  # the reference gets as many threads as XLA's CPU client uses
            reference = ReferenceProcess(case.reference, len(os.sched_getaffinity(0)))
        except ReferenceFailed as err:
            reference_error = str(err)
    try:
        jax.block_until_ready(timed(*args))  # warm-up
        if reference is not None:
            reference.run()  # its warm-up
        for _ in range(case.repeats):
            times.append(_time_once(timed, args))
            if reference is not None:
                reference_times.append(reference.run())
        if reference is not None:
            reference_peak = reference.peak_mb()
    except ReferenceFailed as err:  # ours goes on alone
        reference_error, reference_times = str(err), []
        times += [_time_once(timed, args) for _ in range(case.repeats - len(times))]
    finally:
        if reference is not None:
            reference.close()
    median = statistics.median(times)
    row = {"name": case.name, "compile_s": compile_s, "median_s": median, "min_s": min(times), "runs": case.repeats,
           "gflops_per_s": (flops / median / 1e9) if flops else None, "peak_mem_mb": peak_memory_mb(),
           "note": case.note}
    if case.units:
        row["throughput"] = f"{case.units_per_call / median:.2f} {case.units}/s"
    if reference_times:
        info = reference.info
        reference_median = statistics.median(reference_times)
        row.update(vs_reference=median / reference_median, reference_median_s=reference_median,
                   reference_min_s=min(reference_times), reference_peak_mb=reference_peak,
                   reference_note=f"{case.reference.note}: PyTorch {info['torch']}, {info['threads']} threads, "
                                  f"{case.reference.kwargs['dtype']}")
    elif reference_error:
        row["reference_error"] = reference_error
    return row
