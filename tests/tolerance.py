"""How the tests compare floating-point results: one rule, stated once, the same on every CPU kind.

Two float32 computations of one network that sum in another order (XLA against PyTorch, AMD against Intel,
one kernel formulation against another) differ by a few units of rounding of the *largest* values they carry,
not of each element: an element near zero in a tensor whose values reach 100 inherits an absolute error of
the order of 100 * 1e-7 * (depth of the sums).  So a comparison's tolerance is relative to the magnitude of
the tensor compared:

    |actual - desired| <= rel * max|desired| + floor        (elementwise)

`rel` defaults to `FLOAT32_REL` = 1e-5.  Against the PyTorch references' encoders the recorded errors are
1.0e-6 to 1.3e-6 of the tensor's maximum on an Intel Xeon and 2.4e-6 on an AMD EPYC (issue 31's failure:
2.3e-4 at values near 94), so the rule keeps a margin of 4x or more; a single weight perturbed by 1e-3
moves the same outputs by 4e-5 to 2.6e-4 of their maximum, so the rule still fails such an error by 4x or
more (`tests/test_raft_stereo_parity.py::test_parity_check_catches_a_perturbed_weight` shows it).

Disparities keep the project's absolute bar instead (`DISPARITY_PX` = 1e-3 px against the references), since
that bar is the specification, not a rounding estimate.

With `RGBNIR_TOLERANCE_LOG=path` every comparison appends one line (test, worst error / allowed error) to
`path`, which gives each comparison's margin on the machine at hand.
"""

from __future__ import annotations

import json
import os

import numpy as np

FLOAT32_REL = 1e-5   # float32 networks and kernels against another float32 evaluation order
BFLOAT16_REL = 3e-2  # bfloat16 kernels against float32 (8 significant bits, sums of hundreds of terms)
DISPARITY_PX = 1e-3  # the project's bar against the PyTorch references, in pixels


def allowed_error(desired, *, rel: float = FLOAT32_REL, floor: float = 0.0) -> float:
    """The absolute tolerance `rel * max|desired| + floor` for one comparison."""
    desired = np.asarray(desired, np.float64)
    scale = float(np.max(np.abs(desired))) if desired.size else 0.0
    return rel * scale + floor


def _log(worst: float, tol: float) -> None:
    path = os.environ.get("RGBNIR_TOLERANCE_LOG")
    if path:
        with open(path, "a") as f:
            f.write(json.dumps({"test": os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0],
                                "worst": worst, "allowed": tol,
                                "ratio": worst / tol if tol else float("inf")}) + "\n")


def assert_close(actual, desired, *, rel: float = FLOAT32_REL, floor: float = 0.0, err_msg: str = "") -> None:
    """Assert `|actual - desired| <= rel * max|desired| + floor` everywhere (shapes must agree).

    actual, desired: arrays of any shape (jax or numpy, any float dtype; compared in float64).
    rel: tolerance relative to the largest magnitude in `desired`; floor: an absolute addition, for tensors
    that may be all zero or whose error has an absolute source (e.g. a finite-difference step).
    """
    a = np.asarray(actual, np.float64)
    d = np.asarray(desired, np.float64)
    assert a.shape == d.shape, f"shapes differ: {a.shape} vs {d.shape} {err_msg}"
    tol = allowed_error(d, rel=rel, floor=floor)
    diff = np.abs(a - d)
    worst = float(np.max(diff)) if diff.size else 0.0
    _log(worst, tol)
    if not np.isfinite(a).all() or not worst <= tol:
        index = np.unravel_index(int(np.nanargmax(diff)), diff.shape) if diff.size else ()
        bad = int(np.sum(~(diff <= tol)))
        raise AssertionError(
            f"{bad} of {diff.size} elements differ by more than {tol:.3g} ({rel:g} x max|desired| + {floor:g}); "
            f"worst {worst:.3g} at {index}: "
            f"{a[index] if diff.size else ''} vs {d[index] if diff.size else ''} {err_msg}")


def assert_disparity_close(actual, desired, *, px: float = DISPARITY_PX, err_msg: str = "") -> None:
    """Assert two disparity (or flow) maps agree within `px` pixels everywhere: the project's parity bar."""
    assert_close(actual, desired, rel=0.0, floor=px, err_msg=err_msg)
