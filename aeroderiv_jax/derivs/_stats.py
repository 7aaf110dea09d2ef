"""Statistics of per-sample derivatives (Eq. 25), constant terms, reconstruction, results tables.

Conventions.

* **Eq. 25**: RSTD = 100 * std / |AVG| in percent (the printed Eq. 25 divides by AVG; its absolute
  value is meant). For network derivatives the std is the *population* std over the samples
  (ddof=0): the samples are the whole record, not a draw from it, and nothing in the paper points
  to a sample correction (with 2128 samples the two differ by 0.02 %). ``ddof`` selects it.
* Axes: per-sample derivative arrays are (samples, n_out, n_in), or (seeds, samples, n_out, n_in)
  for a stack of seeds (:func:`aeroderiv_jax.derivs.pdm_seeds`); constants are (samples, n_out)
  or (seeds, samples, n_out).
* **Constant terms** (the paper's CY0, Cl0, Cn0): at each sample the measured coefficient minus
  the derivative-weighted motion terms, C0(k) = C(k) - sum_i (dC/dx_i)(k) x_i(k), i.e. the
  intercept of the network's tangent plane at that sample; Table 2 gives their AVG and RSTD over
  the samples.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from .._keys import derivative_key
from ..nn import Model
from ._checks import batch_ndim, check_samples, input_names, output_names
from ._delta import DEFAULT_REL_STEP, _check_scheme, _perturbed_all, _steps
from ._pdm import _derivative_fn, pdm, pdm_seeds

__all__ = [
    "AvgRstd",
    "OVER",
    "avg_rstd",
    "seed_stats",
    "constants",
    "reconstruct",
    "reconstruct_linear",
    "reconstruct_from_table",
    "derivative_rms_history",
    "derivative_keys",
    "results_table",
    "truth_table",
    "method_tables",
]

#: What :func:`seed_stats` and :func:`results_table` average over.
OVER = ("samples", "seeds", "both")


class AvgRstd(NamedTuple):
    """AVG, std and RSTD % (Eq. 25) of a set of values."""

    avg: jnp.ndarray
    std: jnp.ndarray
    rstd_pct: jnp.ndarray


@partial(jax.jit, static_argnames=("axis", "ddof"))
def _avg_rstd(v, axis, ddof):
    avg = jnp.mean(v, axis=axis)
    std = jnp.std(v, axis=axis, ddof=ddof)
    return AvgRstd(avg, std, 100.0 * std / jnp.abs(avg))


def avg_rstd(values, axis=0, *, ddof: int = 0) -> AvgRstd:
    """Eq. 25 over ``axis`` (an int or a tuple): AVG, std (``ddof``; population by default) and
    RSTD = 100 std / |AVG| %. A zero AVG gives an infinite RSTD."""
    axis = tuple(int(a) for a in axis) if isinstance(axis, (tuple, list)) else int(axis)
    return _avg_rstd(jnp.asarray(values), axis, int(ddof))


def seed_stats(values, over: str = "both", *, ddof: int = 0) -> AvgRstd:
    """Eq. 25 for values with axes (seeds, samples, ...).

    ``over="samples"``: over the samples of each seed (result keeps the seed axis);
    ``"seeds"``: each seed's sample AVG first, then AVG and RSTD of those over the seeds (how much
    the estimate moves from one initialisation to another); ``"both"``: pooled over seeds and
    samples.
    """
    v = jnp.asarray(values)
    if over not in OVER:
        raise AeroderivError(f"over={over!r}: expected one of {', '.join(OVER)}")
    if v.ndim < 2:
        raise AeroderivError(f"seed_stats: values of shape {v.shape}; expected (seeds, samples, ...)")
    if over == "samples":
        return avg_rstd(v, 1, ddof=ddof)
    if over == "seeds":
        return avg_rstd(np.mean(np.asarray(v), axis=1), 0, ddof=ddof)
    return avg_rstd(v, (0, 1), ddof=ddof)


def _as_derivs(model_or_derivs, X):
    if isinstance(model_or_derivs, Model):
        m = model_or_derivs
        return pdm_seeds(m, X) if batch_ndim(m) == 1 else pdm(m, X)
    return jnp.asarray(model_or_derivs)


def constants(model_or_derivs, X, Y):
    """Per-sample constant terms C0(k) = Y(k) - sum_i D(k)_i x_i(k) (the paper's CY0, Cl0, Cn0).

    ``model_or_derivs``: per-sample derivatives (samples, n_out, n_in) or (seeds, samples, n_out,
    n_in) from any method, or a model (then its PDM derivatives are used). ``X`` (samples, n_in)
    physical inputs, ``Y`` (samples, n_out) measured coefficients. Returns (samples, n_out), or
    (seeds, samples, n_out). Take :func:`avg_rstd` over the samples for Table 2's AVG and RSTD.
    """
    D = _as_derivs(model_or_derivs, X)
    X = jnp.asarray(X, D.dtype)
    Y = jnp.asarray(Y, D.dtype)
    if D.ndim not in (3, 4) or D.shape[-3:] != (X.shape[0], Y.shape[-1], X.shape[-1]) or Y.shape[0] != X.shape[0]:
        raise AeroderivError(
            f"constants: derivatives {D.shape}, X {X.shape}, Y {Y.shape} do not conform; expected "
            "([seeds,] samples, n_out, n_in), (samples, n_in), (samples, n_out)"
        )
    return _constants(D, X, Y)


@jax.jit
def _constants(D, X, Y):
    return Y - jnp.einsum("...kji,ki->...kj", D, X)


def reconstruct(derivs, const, X):
    """Coefficients rebuilt from derivatives and constants: C(k) = C0 + sum_i D_i x_i(k) (Figs. 8-13).

    ``derivs`` is (n_out, n_in) (e.g. the AVG of the PDM derivatives) or per sample
    (samples, n_out, n_in); ``const`` is (n_out,) or (samples, n_out). Returns (samples, n_out).
    With per-sample derivatives *and* per-sample constants from :func:`constants` this returns the
    measured coefficients exactly (that is how the constants are defined); the paper's figures
    use the averaged values.
    """
    D = jnp.asarray(derivs)
    X = jnp.asarray(X, D.dtype)
    c = jnp.asarray(const, D.dtype)
    if X.ndim != 2 or D.shape[-1] != X.shape[1] or c.shape[-1] != D.shape[-2]:
        raise AeroderivError(f"reconstruct: derivatives {D.shape}, constants {c.shape}, X {X.shape} do not conform")
    return _reconstruct(D, c, X)


@jax.jit
def _reconstruct(D, c, X):
    if D.ndim == 2:
        return c + X @ D.T
    return c + jnp.einsum("kji,ki->kj", D, X)


def reconstruct_linear(c0, coeffs, X):
    """An equation-error (EEM) model's coefficients: C = c0 + X coeffs^T (Eqs. 1-3; Figs. 8-13).

    ``c0`` (n_out,), ``coeffs`` (n_out, n_in), ``X`` (samples, n_in) -> (samples, n_out).
    """
    return reconstruct(coeffs, c0, X)


def reconstruct_from_table(table: Mapping, X, inputs: Sequence[str], outputs: Sequence[str]):
    """Rebuild coefficients from any results table (PDM, delta, EEM, truth): C = C_0 + sum C_x x.

    Uses the table's AVG values under the keys :func:`aeroderiv_jax._keys.derivative_key` gives
    (``CY_0``, ``CY_beta``, ``Cl_p`` ...). Returns (samples, n_out).
    """
    try:
        c0 = [float(table[derivative_key(o, "0")]["avg"]) for o in outputs]
        D = [[float(table[derivative_key(o, i)]["avg"]) for i in inputs] for o in outputs]
    except KeyError as e:
        raise AeroderivError(f"reconstruct_from_table: table has no entry {e.args[0]!r}") from None
    dt = jnp.result_type(float)
    return reconstruct(jnp.asarray(D, dt), jnp.asarray(c0, dt), X)


def derivative_rms_history(model: Model, snapshots, X, *, iter_axis: int = 0):
    """RMS over the samples of every PDM derivative at every kept training iterate (Figs. 4-5).

    ``snapshots`` is the params pytree the trainer kept (``TrainResult.snapshots``): the model's
    own axes plus one axis of kept iterations at ``iter_axis`` and possibly a seed axis. The
    trainer puts the kept-iteration axis after its batch axes - leaves (batch..., n_snapshots,
    ...) - so pass ``iter_axis=1`` for ``batch="outputs"`` or ``"seeds"`` and ``iter_axis=2`` for
    ``"seeds_outputs"`` (0 for a single network). ``model`` supplies scalings, gain and layout.
    No training is rerun.
    Returns (iterations, n_out, n_in) - or (iterations, seeds, n_out, n_in) - with
    sqrt(mean_k D(k)^2) for each derivative.
    """
    return derivative_history(model, snapshots, X, iter_axis=iter_axis)[1]


def derivative_history(model: Model, snapshots, X, *, iter_axis: int = 0):
    """Mean and RMS over the samples of every PDM derivative at every kept training iterate.

    Same arguments as :func:`derivative_rms_history`; returns ``(avg, rms)``, each (iterations,
    [seeds,] n_out, n_in). One kept iterate is evaluated at a time (``lax.map``), so the memory
    is that of one PDM evaluation of all seeds, however many iterates were kept.
    """
    snaps = jax.tree_util.tree_map(lambda w: jnp.moveaxis(jnp.asarray(w), iter_axis, 0), snapshots)
    extra = batch_ndim(model, snaps)
    if extra not in (1, 2):
        raise AeroderivError(
            f"derivative_history: snapshots' first weight matrix has shape {snaps[0].shape}; "
            f"expected (iterations, [seeds,] ...) of a {model.layout!r} model"
        )
    X = check_samples(model, X, "derivative_history")
    return _history(model, snaps, X, extra == 2)


@jax.jit
def _avg_rms_one(model: Model, X):
    D = jax.vmap(_derivative_fn(model, 1))(X)
    return jnp.mean(D, axis=0), jnp.sqrt(jnp.mean(D * D, axis=0))


def _history(model, snaps, X, seeds):
    def at(params):
        if seeds:
            return jax.vmap(lambda p: _avg_rms_one(model.replace(params=p), X))(params)
        return _avg_rms_one(model.replace(params=params), X)

    # one kept iterate at a time: memory stays that of one PDM evaluation
    return jax.lax.map(at, snaps)


def derivative_keys(inputs: Sequence[str], outputs: Sequence[str]) -> list[list[str]]:
    """Table keys of a derivative array's (n_out, n_in) entries: ``[["CY_beta", "CY_p", ...], ...]``."""
    return [[derivative_key(o, i) for i in inputs] for o in outputs]


def _jsonable(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def results_table(
    per_sample_derivs,
    constants_,
    inputs: Sequence[str],
    outputs: Sequence[str],
    *,
    over: str = "both",
    ddof: int = 0,
) -> dict:
    """One method's results table: ``{"CY_0": {"avg": ..., "rstd_pct": ...}, "CY_beta": ..., ...}``.

    ``per_sample_derivs`` (samples, n_out, n_in) and ``constants_`` (samples, n_out) - e.g. from
    :func:`pdm` and :func:`constants` - give AVG and RSTD (Eq. 25) over the samples. With a seed
    axis in front ((seeds, samples, ...)) ``over`` says how: pooled over seeds and samples
    (``"both"``, default) or the spread of the seeds' sample averages (``"seeds"``). Keys come from
    :func:`aeroderiv_jax._keys.derivative_key` (pstar -> p, rstar -> r); for each output the
    constant first, then the inputs in order. Values are Python floats; a non-finite value (an
    RSTD of a zero AVG) is ``None``. JSON-serialisable as it is.
    """
    D = jnp.asarray(per_sample_derivs)
    C = jnp.asarray(constants_)
    n_out, n_in = len(outputs), len(inputs)
    seeds = D.ndim == 4
    if D.ndim not in (3, 4) or D.shape[-2:] != (n_out, n_in) or C.shape != D.shape[:-1]:
        raise AeroderivError(
            f"results_table: derivatives {D.shape} and constants {C.shape} do not fit outputs "
            f"{tuple(outputs)} x inputs {tuple(inputs)} (expected ([seeds,] samples, {n_out}, {n_in}) "
            f"and ([seeds,] samples, {n_out}))"
        )
    if seeds:
        if over == "samples":
            raise AeroderivError("results_table: over='samples' keeps the seed axis; use 'both' or 'seeds'")
        sd, sc = seed_stats(D, over, ddof=ddof), seed_stats(C, over, ddof=ddof)
    else:
        sd, sc = avg_rstd(D, 0, ddof=ddof), avg_rstd(C, 0, ddof=ddof)
    da, dr = np.asarray(sd.avg), np.asarray(sd.rstd_pct)
    ca, cr = np.asarray(sc.avg), np.asarray(sc.rstd_pct)
    table = {}
    for j, o in enumerate(outputs):
        table[derivative_key(o, "0")] = {"avg": _jsonable(ca[j]), "rstd_pct": _jsonable(cr[j])}
        for i, name in enumerate(inputs):
            table[derivative_key(o, name)] = {"avg": _jsonable(da[j, i]), "rstd_pct": _jsonable(dr[j, i])}
    return table


def truth_table(truth: Mapping[str, float]) -> dict:
    """A known truth (e.g. a simulation's ``meta["truth"]``) in table form: RSTD ``None``."""
    return {str(k): {"avg": _jsonable(v), "rstd_pct": None} for k, v in truth.items()}


def method_tables(
    model: Model,
    X,
    Y,
    *,
    methods: Sequence[str] = ("PDM", "delta"),
    rel_step: float = DEFAULT_REL_STEP,
    steps=None,
    scheme: str = "central",
    over: str = "both",
) -> dict:
    """Results tables of a trained model for several methods: ``{"PDM": table, "delta": table}``.

    Methods: ``"PDM"`` (:func:`pdm`), ``"delta"`` (:func:`delta_method` with ``scheme``),
    ``"modified_delta"``, ``"zero"`` (:func:`zero_method`); the constants of each come from
    :func:`constants` with that method's derivatives and the measured ``Y``. A model with a seed
    axis is handled per seed and summarised with ``over`` (see :func:`results_table`). Add the EEM
    table (``eem_table(...)["EEM"]``) and a :func:`truth_table` beside these for one report.
    """
    X = check_samples(model, X, "method_tables")
    Y = jnp.asarray(Y, X.dtype)
    outs = output_names(model)
    if Y.ndim != 2 or Y.shape != (X.shape[0], len(outs)):
        raise AeroderivError(
            f"method_tables: Y has shape {Y.shape}; expected ({X.shape[0]}, {len(outs)}) for outputs {', '.join(outs)}"
        )
    extra = batch_ndim(model)
    if extra > 1:
        raise AeroderivError(f"method_tables: params carry {extra} leading axes; expected 0 or 1 (seeds)")
    _check_scheme(scheme)
    h = _steps(model, rel_step, steps, "method_tables")
    kinds = {"delta": (scheme, False), "modified_delta": ("forward", False), "zero": (scheme, True)}
    out = {}
    for name in methods:
        if name == "PDM":
            D = pdm_seeds(model, X) if extra else pdm(model, X)
        elif name in kinds:
            sch, zero = kinds[name]
            if extra:
                D = jax.vmap(lambda p: _perturbed_all(model.replace(params=p), X, h, sch, zero))(model.params)
            else:
                D = _perturbed_all(model, X, h, sch, zero)
        else:
            raise AeroderivError(f"method {name!r}: expected PDM, delta, modified_delta or zero")
        out[name] = results_table(D, constants(D, X, Y), input_names(model), outs, over=over)
    return out
