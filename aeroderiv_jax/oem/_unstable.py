"""FVSysID's simulated unstable aircraft (test cases 6-10): the model, its data, the methods.

Short-period motion of an aircraft with an unstable pitch mode (``unStabAC_sim.asc``: 251
samples, dt 0.05 s; columns t, pilot command DPlt, w, q, de, az; SI), states w (m/s), q (rad/s),
input de (rad), outputs az (m/s^2), w, q; u0 = 44.5695 m/s:

    wdot = Z_w w + (u0 + Z_q) q + Z_de de
    qdot = M_w w + M_q q + M_de de
    az   = Z_w w + Z_q q + Z_de de

x0 = the first measured w, q (zero in the record). Z_q is held at -1.4768 as in FVSysID's runs.
The simulation's truth: Z_w -1.4249, Z_q -1.4768, M_w 0.2163, M_q -3.7067 (eigenvalues
+0.69343, -5.82503); the record's data are noise-free.

Methods (:data:`METHODS`, the transformations of :mod:`._transforms`):

* ``plain`` (TC08): output error integrated open loop; converges to a wrong, *stable* model
  (eigenvalues -0.087, -3.149) with residuals 1e4 times the others': the result's
  ``fit_quality`` is "poor" and ``success`` False.
* ``regression`` (TC06): measured w and q in the state equations and in az
  (:func:`~aeroderiv_jax.oem.measured_states_as_inputs`).
* ``decoupled`` (closest to TC07): the measured w in the q equation, the w equation on the
  model's q (a stable cascade). FVSysID's quoted TC07 numbers lie within 0.4-3.3 of their CRBs
  of this variant's, with the same CRBs; ``decoupled_full`` (measured q in the w equation too,
  the textbook reading) is 3-27 CRBs away with CRBs up to 5 times larger.
* ``stabilized`` (TC09): w pulled towards its measurement, w_k <- w_k + 0.05 (w_meas - w_k),
  after each sample's output.
* ``eigen_shift`` (TC10): data times exp(-0.7 t), Z_w and M_q shifted by -0.7 in the model.
"""

from __future__ import annotations

import functools
import os

import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from . import _transforms as T
from ._model import OemData, OemModel, oem_data

__all__ = ["unstable_short_period", "unstable_data", "read_unstable", "UNSTABLE_METHODS",
           "UNSTABLE_U0", "UNSTABLE_TRUTH", "UNSTABLE_COLUMNS"]

UNSTABLE_U0 = 44.5695
UNSTABLE_COLUMNS = ("t", "dplt", "w", "q", "de", "az")
UNSTABLE_METHODS = ("plain", "regression", "decoupled", "decoupled_full", "stabilized",
                    "eigen_shift")
#: the simulation's parameters (FVSysID) and the eigenvalues they give
UNSTABLE_TRUTH = {"Z_w": -1.4249, "Z_q": -1.4768, "M_w": 0.2163, "M_q": -3.7067}
_NAMES = ("Z_w", "Z_q", "Z_de", "M_w", "M_q", "M_de")
_START = (-1.22871, -1.47680, -4.20491, 0.116197, -2.70670, -18.7718)  # FVSysID TC08
STABILIZATION_GAIN = 0.05
EIGEN_SHIFT = 0.7


def _state(x, u, th):
    w, q, de = x[0], x[1], u[0]
    return jnp.stack([th["Z_w"] * w + (UNSTABLE_U0 + th["Z_q"]) * q + th["Z_de"] * de,
                      th["M_w"] * w + th["M_q"] * q + th["M_de"] * de])


def _output(x, u, th):
    w, q, de = x[0], x[1], u[0]
    return jnp.stack([th["Z_w"] * w + th["Z_q"] * q + th["Z_de"] * de, w, q])


@functools.lru_cache(maxsize=None)
def _base() -> OemModel:
    return OemModel("unstable_short_period", states=("w", "q"), inputs=("de",),
                    outputs=("az", "w", "q"), start=dict(zip(_NAMES, _START)),
                    state=_state, output=_output, fixed=frozenset({"Z_q"}),
                    doc=__doc__)


@functools.lru_cache(maxsize=None)
def _method_model(method: str) -> OemModel:
    m = _base()
    if method == "plain":
        return m
    if method == "regression":
        return T.measured_states_as_inputs(m)
    if method == "decoupled":
        return T.decoupled(m, {"q": ("w",)})
    if method == "decoupled_full":
        return T.decoupled(m)
    if method == "stabilized":
        return T.stabilized(m, {"w": STABILIZATION_GAIN})
    return T.eigen_shifted(m, EIGEN_SHIFT)


def _check_method(method: str) -> str:
    if method not in UNSTABLE_METHODS:
        raise AeroderivError(f"unstable_short_period: unknown method {method!r} "
                             f"(one of {', '.join(UNSTABLE_METHODS)})")
    return method


def unstable_short_period(method: str = "plain") -> OemModel:
    """The unstable short-period model (module docstring) as fitted by ``method``, one of
    :data:`UNSTABLE_METHODS`; start values FVSysID's TC08, Z_q fixed. Data:
    :func:`unstable_data` with the same method. The same model object for the same method
    (compiled once)."""
    return _method_model(_check_method(method))


def read_unstable(path) -> dict:
    """The columns of ``unStabAC_sim.asc`` (t, dplt, w, q, de, az; SI) as a dict of arrays."""
    from ..flight import read_matrix

    m = read_matrix(path)
    if m.ndim != 2 or m.shape[1] != 6:
        raise AeroderivError(f"{os.fspath(path)}: {m.shape[1] if m.ndim == 2 else 0} columns, "
                             "expected 6 (t, DPlt, w, q, de, az)")
    if m.shape[0] < 4:
        raise AeroderivError(f"{os.fspath(path)}: fewer than four samples")
    if not np.all(np.isfinite(m)):
        r = int(np.flatnonzero(~np.all(np.isfinite(m), axis=1))[0]) + 1
        raise AeroderivError(f"{os.fspath(path)}: row {r} is not finite")
    if not np.all(np.diff(m[:, 0]) > 0):
        raise AeroderivError(f"{os.fspath(path)}: time (column 1) does not increase")
    return dict(zip(UNSTABLE_COLUMNS, (m[:, k].copy() for k in range(6))))


def _columns(source) -> tuple[dict, str]:
    """Channels from the .asc record or a CSV (``aeroderiv data unstable``'s, or any CSV with
    t, w, q, de, az)."""
    if isinstance(source, dict):
        return source, "data"
    path = os.fspath(source)
    if path.lower().endswith(".csv"):
        from ..flight import read_csv

        fl = read_csv(path, sidecar=False, on_degrees="ignore")
        missing = [c for c in ("w", "q", "de", "az") if c not in fl]
        if missing:
            raise AeroderivError(f"{path}: missing channel(s) {', '.join(missing)} "
                                 "(unstable_short_period needs t, w, q, de, az)")
        return {"t": fl.t, **{c: np.asarray(fl[c], float) for c in ("w", "q", "de", "az")}}, path
    return read_unstable(path), path


def unstable_data(source, method: str = "plain") -> OemData:
    """:func:`unstable_short_period`'s data for ``method``: outputs az, w, q, input de (the
    measured w, q appended for the methods that feed them in; multiplied by exp(-0.7 t) for
    ``eigen_shift``), x0 = the first measured w, q. ``source``: the .asc record, a CSV with
    columns t, w, q, de, az, or a dict of those arrays."""
    _check_method(method)
    ch, name = _columns(source)
    t = np.asarray(ch["t"], float)
    dt = float(np.median(np.diff(t)))
    if not dt > 0 or np.max(np.abs(np.diff(t) - dt)) > 1e-6 * dt:
        raise AeroderivError(f"{name}: time is not evenly sampled (one segment expected)")
    z = np.column_stack([ch["az"], ch["w"], ch["q"]])
    u = np.asarray(ch["de"], float)[:, None]
    data = oem_data(z, u, dt, z[0, 1:3].copy(), [t])
    model = _method_model(method)
    if method in ("regression", "decoupled", "decoupled_full", "stabilized"):
        data = T.with_measured_states(model.base, data)
    elif method == "eigen_shift":
        data = T.eigen_shift_data(data, EIGEN_SHIFT)
    return data


def truth_eigenvalues() -> np.ndarray:
    """Eigenvalues of the simulation's true short-period matrix."""
    th = UNSTABLE_TRUTH
    A = np.array([[th["Z_w"], UNSTABLE_U0 + th["Z_q"]], [th["M_w"], th["M_q"]]])
    return np.sort(np.linalg.eigvals(A).real)[::-1]
