"""How a training run ended: one status code per network (per member of a vmapped batch).

Modelled on optimistix's ``RESULTS``: a run never ends silently. A NaN or inf anywhere is
``NONFINITE`` (the last finite parameters are kept), never "converged".

The codes fall in three classes, defined here once for :func:`~aeroderiv_jax.train.train`,
the study and the fit: a **normal end** (:data:`NORMAL_END`), a **failure**
(:data:`FAILED_STATUSES`) and **INTERRUPTED**, which is neither. A run is **ok**
(:func:`status_ok`) when it ended normally or was interrupted: either way its parameters are a
finite iterate of the algorithm (after Ctrl-C, that of the last completed chunk), fit to be
used; a failure's are not.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

__all__ = [
    "Status",
    "status_message",
    "NORMAL_END",
    "FAILED_STATUSES",
    "OK_STATUSES",
    "status_ok",
    "status_failed",
]


class Status(IntEnum):
    """Status codes carried (as int32 arrays) by every training state and result.

    Classes: a normal end (CONVERGED, MAX_STEPS, STALLED: the run stopped by its own rule;
    STALLED is the best the dtype allows); a failure (NONFINITE, DIVERGED, SOLVER_FAILED: the
    parameters are not to be used); INTERRUPTED (stopped by the user between chunks: not a
    normal end, not a failure). **ok** means "not a failure and ended": a normal end or
    INTERRUPTED (:func:`status_ok`); RUNNING is never ok (no result carries it).
    """

    #: internal: the run has not ended yet (never returned by :func:`train`)
    RUNNING = -1
    #: the gradient norm fell to the tolerance (or the solver's own criterion was met)
    CONVERGED = 0
    #: the iteration limit was reached first
    MAX_STEPS = 1
    #: a cost, gradient or curvature evaluated to NaN/inf; the last finite parameters are kept
    NONFINITE = 2
    #: SCG: no step can change the weights any more at this precision (lambda grew unbounded)
    STALLED = 3
    #: stopped by the user (Ctrl-C / KeyboardInterrupt) between chunks of iterations
    INTERRUPTED = 4
    #: gradient descent: the cost grew beyond the divergence threshold (learning rate too large)
    DIVERGED = 5
    #: an external solver (optimistix / jaxopt) reported a failure of its own
    SOLVER_FAILED = 6


#: a normal end: the run stopped by its own rule
NORMAL_END = (int(Status.CONVERGED), int(Status.MAX_STEPS), int(Status.STALLED))
#: a failure: the parameters are not a usable iterate (a study leaves such seeds out)
FAILED_STATUSES = (int(Status.NONFINITE), int(Status.DIVERGED), int(Status.SOLVER_FAILED))
#: ok: a normal end, or INTERRUPTED (the last completed chunk's iterate)
OK_STATUSES = NORMAL_END + (int(Status.INTERRUPTED),)


def status_ok(status) -> np.ndarray:
    """True where a status code is ok (:data:`OK_STATUSES`: a normal end or INTERRUPTED)."""
    return np.isin(np.asarray(status), OK_STATUSES)


def status_failed(status) -> np.ndarray:
    """True where a status code is a failure (:data:`FAILED_STATUSES`)."""
    return np.isin(np.asarray(status), FAILED_STATUSES)


_MESSAGES = {
    Status.RUNNING: "still running",
    Status.CONVERGED: "converged: the gradient norm fell to the tolerance "
    "(a zero gradient at the start converges at iteration 0)",
    Status.MAX_STEPS: "stopped at the iteration limit (max_iters) before the gradient tolerance",
    Status.NONFINITE: "stopped: a cost, gradient or curvature was NaN or inf; the parameters "
    "returned are the last finite ones (check the data and the initial weights)",
    Status.STALLED: "stalled: the cost cannot decrease further at this floating-point precision "
    "(the scale parameter lambda grew until no step changes the weights); the parameters are "
    "the best found",
    Status.INTERRUPTED: "interrupted by the user; the parameters are those of the last completed "
    "chunk of iterations",
    Status.DIVERGED: "diverged: the cost grew beyond diverge_factor times its initial value "
    "(learning rate too large); the parameters are those before the divergent step",
    Status.SOLVER_FAILED: "the external solver reported a failure (line search or linear solve)",
}


def status_message(code) -> str:
    """One-line message for a status code (an int, a :class:`Status`, or a 0-d array).

    For an array of codes (a vmapped batch) the distinct codes are summarised with counts.
    """
    arr = np.asarray(code)
    if arr.ndim == 0:
        try:
            return _MESSAGES[Status(int(arr))]
        except ValueError:
            return f"unknown status code {int(arr)}"
    values, counts = np.unique(arr, return_counts=True)
    parts = []
    for v, c in zip(values, counts):
        try:
            name = Status(int(v)).name
        except ValueError:
            name = f"code {int(v)}"
        parts.append(f"{c} x {name}")
    return f"{arr.size} networks: " + ", ".join(parts)
