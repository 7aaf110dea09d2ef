"""The PDM through the stall: a general network's local lift-curve slope against Kirchhoff's.

The record: ATTAS's quasi-steady stall approach (``fAttas_qst01``), read by the output-error
method's data builder (:func:`aeroderiv_jax.oem.stall_data_from_record`), so that the network and
Kirchhoff's model (:func:`aeroderiv_jax.oem.stall_kirchhoff`) see the same samples, the same
alphadot (the 8-point derivative of the chain's alpha) and the same Mach.

* the network: inputs alpha, alphadot, q* = q cbar / (2 V), de, Mach (:data:`STALL_NET_INPUTS`)
  to CL, CD, Cm (:data:`STALL_NET_OUTPUTS`), a general architecture (default
  ``per_output:8,8``), trained by :func:`aeroderiv_jax.fitting.fit_flight`; its local dC/dalpha
  at every sample by :func:`aeroderiv_jax.derivs.pdm_seeds` (``jax.jacfwd``), per seed;
* Kirchhoff's analytic dC/dalpha (:func:`kirchhoff_slopes`): ``jax.grad`` of the fitted static
  model's output function with respect to its input alpha at each sample, the other inputs
  (alphadot, q, V, de, Mach) held - the same partial derivative the network's Jacobian holds;
* the equation-error constant: least squares of each coefficient on (1, the network's inputs).

Strokes: a sample is on the up-stroke when alphadot >= 0 and on the down-stroke when alphadot <
0 - the switch of Kirchhoff's hysteresis (tau2n = 0 for alphadot >= 0). :func:`slope_bins`
compares the two slopes per alpha bin and stroke (the seed spread of the PDM's bin means beside
them); :func:`kirchhoff_twin` replaces the measured coefficients by the fitted Kirchhoff model's
outputs (plus white noise of the fit's residual level), a data set with a known slope on the
record's own inputs: what the PDM gives there says whether these inputs can determine the
slope at all.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ..aircraft import ATTAS, Aircraft
from ..fitting import FitConfig, FitResult, fit_flight
from ..flight import FlightData

__all__ = ["STALL_NET_INPUTS", "STALL_NET_OUTPUTS", "STALL_CONFIG", "StallSlopes", "SlopeBins",
           "StallStudy", "stall_flight", "kirchhoff_slopes", "kirchhoff_twin", "pdm_alpha_slopes",
           "slope_bins", "stall_study"]

STALL_NET_INPUTS = ("alpha", "alphadot", "qstar", "de", "mach")
STALL_NET_OUTPUTS = ("CL", "CD", "Cm")
#: the default network of :func:`stall_study`: one 5 -> 8 -> 8 -> 1 network per coefficient
STALL_CONFIG = FitConfig(inputs=STALL_NET_INPUTS, outputs=STALL_NET_OUTPUTS, arch="per_output:8,8",
                         iterations=3000, seeds=5)
# the Kirchhoff model's inputs and outputs (aeroderiv_jax.oem.STALL_INPUTS / STALL_OUTPUTS)
_K_INPUTS = ("alpha", "alphadot", "q", "V", "de", "mach")
_K_OUTPUTS = ("CD", "CL", "Cm")


class StallSlopes(NamedTuple):
    """dC/dalpha (per rad) at every sample, by the PDM, Kirchhoff's model and the EEM.

    alpha, alphadot: (samples,) rad, rad/s. upstroke: (samples,) alphadot >= 0. outputs: the
    coefficients (order of the last axes). pdm: (seeds, samples, outputs) the networks' local
    slopes; ok: (seeds,) the seeds whose training ended well (the statistics use only these).
    kirchhoff: (samples, outputs) the fitted model's analytic slopes. eem: (outputs,) the
    least-squares constant.
    """

    alpha: np.ndarray
    alphadot: np.ndarray
    upstroke: np.ndarray
    outputs: tuple
    pdm: np.ndarray
    ok: np.ndarray
    kirchhoff: np.ndarray
    eem: np.ndarray

    def index(self, output: str) -> int:
        if output not in self.outputs:
            raise AeroderivError(f"no slope of {output!r}: outputs are {', '.join(self.outputs)}")
        return self.outputs.index(output)


class SlopeBins(NamedTuple):
    """PDM against Kirchhoff per alpha bin and stroke (:func:`slope_bins`).

    output: the coefficient. edges_deg: (bins + 1,) bin edges in degrees; centres_deg (bins,).
    strokes: ("up", "down", "all") - the first axis of every array below, each (3, bins):
    n samples; kirchhoff: the mean of Kirchhoff's slope over the bin's samples; pdm: the mean
    over the ok seeds of each seed's bin mean; spread: the std (ddof 1; 0 for one seed) of the
    seeds' bin means; lo, hi: their smallest and largest; diff: pdm - kirchhoff; rel: diff /
    |kirchhoff|. NaN where a bin holds fewer than ``min_samples`` samples. eem: the constant.
    """

    output: str
    edges_deg: np.ndarray
    centres_deg: np.ndarray
    strokes: tuple
    n: np.ndarray
    kirchhoff: np.ndarray
    pdm: np.ndarray
    spread: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    diff: np.ndarray
    rel: np.ndarray
    eem: float
    min_samples: int

    def rows(self) -> list[dict]:
        """One dict per (stroke, bin) with enough samples: the table's rows."""
        out = []
        for s, stroke in enumerate(self.strokes):
            for b in range(self.centres_deg.size):
                if not np.isfinite(self.pdm[s, b]):
                    continue
                out.append({"stroke": stroke, "alpha_lo_deg": float(self.edges_deg[b]),
                            "alpha_hi_deg": float(self.edges_deg[b + 1]), "n": int(self.n[s, b]),
                            "kirchhoff": float(self.kirchhoff[s, b]), "pdm": float(self.pdm[s, b]),
                            "spread": float(self.spread[s, b]), "lo": float(self.lo[s, b]),
                            "hi": float(self.hi[s, b]), "diff": float(self.diff[s, b]),
                            "rel": float(self.rel[s, b])})
        return out

    def markdown(self, strokes=("up", "down")) -> str:
        """The per-bin table in Markdown: d<output>/dalpha (per rad) by bin and stroke."""
        lines = [f"d{self.output}/dalpha (1/rad) per 1-degree alpha bin; PDM: mean over seeds of each "
                 f"seed's bin mean, spread = std over seeds [min, max]; EEM constant {self.eem:.3f}",
                 "",
                 "| stroke | alpha (deg) | n | Kirchhoff | PDM | seed spread | seed range | PDM - K | rel. |",
                 "|---|---|---:|---:|---:|---:|---|---:|---:|"]
        for r in self.rows():
            if r["stroke"] not in strokes:
                continue
            lines.append(f"| {r['stroke']} | {r['alpha_lo_deg']:.0f}-{r['alpha_hi_deg']:.0f} | {r['n']} | "
                         f"{r['kirchhoff']:.3f} | {r['pdm']:.3f} | {r['spread']:.3f} | "
                         f"[{r['lo']:.2f}, {r['hi']:.2f}] | {r['diff']:+.3f} | {100 * r['rel']:+.0f}% |")
        return "\n".join(lines)


class StallStudy(NamedTuple):
    """What :func:`stall_study` returns: the slopes, the fits behind them and their residuals.

    flight: the network's channels (:func:`stall_flight`). fit: the networks
    (:class:`~aeroderiv_jax.fitting.FitResult`). estimates: the Kirchhoff parameters the
    analytic slopes use; oem: the output-error fit that gave them (None when they were given).
    eem: the equation-error fit (:class:`~aeroderiv_jax.eem.EemResult`). residual_rms: method
    ("pdm" - the ok seeds' mean -, "kirchhoff", "eem") -> coefficient -> RMS residual.
    """

    slopes: StallSlopes
    flight: FlightData
    fit: FitResult
    estimates: dict
    oem: object
    eem: object
    residual_rms: dict


def _concat(parts) -> np.ndarray:
    return np.concatenate([np.asarray(p, float) for p in parts], axis=0)


def stall_flight(data, aircraft: Aircraft = ATTAS, *, name: str = "stall") -> FlightData:
    """The network's channels from Kirchhoff's data (:func:`aeroderiv_jax.oem.stall_data`'s
    OemData: inputs alpha, alphadot, q, V, de, Mach; outputs CD, CL, Cm): the same samples
    plus q* = q cbar / (2 V), one FlightData segment per data segment."""
    if not isinstance(aircraft, Aircraft):
        raise AeroderivError(f"stall_flight: expected an Aircraft, got {type(aircraft).__name__}")
    u, z = _concat(data.u), _concat(data.z)
    if u.ndim != 2 or u.shape[1] != len(_K_INPUTS) or z.shape[1:] != (len(_K_OUTPUTS),):
        raise AeroderivError(f"stall_flight: expected inputs {_K_INPUTS} and outputs {_K_OUTPUTS}, "
                             f"got arrays of shape {u.shape} and {z.shape}")
    lengths = [np.shape(a)[0] for a in data.u]
    starts = tuple(int(s) for s in np.cumsum([0] + lengths[:-1]))
    if data.t and len(data.t) == len(data.u):
        t = np.concatenate([np.asarray(tt, float) for tt in data.t])
        if not np.all(np.diff(t) > 0):  # segments restart their clocks: lay them end to end
            t = data.dt * np.arange(u.shape[0], dtype=float)
    else:
        t = data.dt * np.arange(u.shape[0], dtype=float)
    ch = {c: u[:, i] for i, c in enumerate(_K_INPUTS)}
    ch.update({c: z[:, i] for i, c in enumerate(_K_OUTPUTS)})
    ch["qstar"] = ch["q"] * float(aircraft.cbar) / (2.0 * ch["V"])
    return FlightData(t, ch, starts, {"aircraft": aircraft.name}, name=name)


def kirchhoff_slopes(model, estimates: Mapping, data) -> np.ndarray:
    """d(CD, CL, Cm)/dalpha of a state-free stall model (:func:`aeroderiv_jax.oem.stall_kirchhoff`)
    with parameters ``estimates`` at every sample of ``data``: ``jax.grad`` of each output of
    the model's output function with respect to the input alpha, the other inputs held.
    Returns (samples, 3) in the model's output order (CD, CL, Cm), per rad."""
    if tuple(model.states):
        raise AeroderivError(f"kirchhoff_slopes: {model.name} has states {model.states}; the "
                             "slope at fixed inputs is defined for the static model only")
    if tuple(model.inputs[:1]) != ("alpha",):
        raise AeroderivError(f"kirchhoff_slopes: {model.name}'s first input is not alpha")
    missing = sorted(set(model.params) - set(estimates))
    if missing:
        raise AeroderivError(f"kirchhoff_slopes: no value for {', '.join(missing)}")
    th = {k: jnp.asarray(float(estimates[k])) for k in model.params}
    U = jnp.asarray(_concat(data.u))
    x = jnp.zeros(0, U.dtype)

    def coef(a, u, j):
        return model.output(x, u.at[0].set(a), th)[j]

    grads = [jax.vmap(jax.grad(coef), in_axes=(0, 0, None))(U[:, 0], U, j)
             for j in range(len(model.outputs))]
    return np.asarray(jnp.stack(grads, axis=-1))


def kirchhoff_twin(model, estimates: Mapping, data, *, noise=None, seed: int = 0):
    """``data`` with its outputs replaced by the model's at ``estimates`` (a data set whose
    slope is known: :func:`kirchhoff_slopes` with the same estimates), plus white Gaussian
    noise of standard deviation ``noise`` per output ((outputs,) or a scalar; None: the RMS
    of the model's residuals on ``data``, per output; 0: none), from ``numpy.random.default_rng(seed)``."""
    from ..oem import simulate_outputs

    y = np.asarray(simulate_outputs(model, data, dict(estimates)))
    lengths = [np.shape(z)[0] for z in data.z]
    y = y.reshape(sum(lengths), -1)
    if noise is None:
        noise = np.sqrt(np.mean((_concat(data.z) - y) ** 2, axis=0))
    noise = np.broadcast_to(np.asarray(noise, float), (y.shape[1],))
    if np.any(~np.isfinite(noise)) or np.any(noise < 0):
        raise AeroderivError(f"kirchhoff_twin: noise {noise} must be finite and >= 0")
    y = y + noise * np.random.default_rng(seed).standard_normal(y.shape)
    zs = np.split(y, np.cumsum(lengths)[:-1])
    return data._replace(z=tuple(zs))


def pdm_alpha_slopes(fit: FitResult, X=None) -> np.ndarray:
    """The networks' dC/dalpha at every row of ``X`` (default the training inputs): (seeds,
    samples, outputs), the alpha column of :func:`aeroderiv_jax.derivs.pdm_seeds`."""
    from ..derivs import pdm_seeds

    inputs = tuple(fit.model.inputs)
    if "alpha" not in inputs:
        raise AeroderivError(f"pdm_alpha_slopes: the model's inputs {inputs} have no alpha")
    D = np.asarray(pdm_seeds(fit.model, fit.X if X is None else jnp.asarray(X)))
    return D[:, :, :, inputs.index("alpha")]


def slope_bins(slopes: StallSlopes, output: str = "CL", *, width_deg: float = 1.0,
               min_samples: int = 5, edges_deg=None) -> SlopeBins:
    """PDM against Kirchhoff per alpha bin (``width_deg`` wide, edges on multiples of it, or
    ``edges_deg``) for the up-stroke, the down-stroke and all samples (:class:`SlopeBins`).

    Per bin: the Kirchhoff mean over its samples; for each ok seed the mean of its PDM slope
    over the same samples, and over the seeds their mean, std (ddof 1), min and max. A sample
    with alpha on an inner edge belongs to the bin above it; the last bin includes its top."""
    j = slopes.index(output)
    if not (np.isfinite(width_deg) and width_deg > 0):
        raise AeroderivError(f"slope_bins: width_deg={width_deg!r}: expected a value > 0")
    ok = np.asarray(slopes.ok, bool)
    if not ok.any():
        raise AeroderivError("slope_bins: no seed trained successfully")
    a = np.degrees(np.asarray(slopes.alpha, float))
    if edges_deg is None:
        lo = np.floor(a.min() / width_deg) * width_deg
        hi = np.ceil(a.max() / width_deg) * width_deg
        nb = max(int(round((hi - lo) / width_deg)), 1)
        edges = lo + width_deg * np.arange(nb + 1)
    else:
        edges = np.asarray(edges_deg, float)
        if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
            raise AeroderivError("slope_bins: edges_deg must increase, at least two of them")
    nb = edges.size - 1
    which = np.clip(np.searchsorted(edges, a, side="right") - 1, 0, nb - 1)
    inside = (a >= edges[0]) & (a <= edges[-1])
    P = np.asarray(slopes.pdm, float)[ok][:, :, j]          # (ok seeds, samples)
    K = np.asarray(slopes.kirchhoff, float)[:, j]
    up = np.asarray(slopes.upstroke, bool)
    masks = (up, ~up, np.ones_like(up))
    shape = (3, nb)
    n = np.zeros(shape, int)
    out = {k: np.full(shape, np.nan) for k in ("kirchhoff", "pdm", "spread", "lo", "hi")}
    for s, m in enumerate(masks):
        for b in range(nb):
            sel = m & inside & (which == b)
            n[s, b] = int(sel.sum())
            if n[s, b] < min_samples:
                continue
            per_seed = P[:, sel].mean(axis=1)
            out["kirchhoff"][s, b] = K[sel].mean()
            out["pdm"][s, b] = per_seed.mean()
            out["spread"][s, b] = per_seed.std(ddof=1) if per_seed.size > 1 else 0.0
            out["lo"][s, b] = per_seed.min()
            out["hi"][s, b] = per_seed.max()
    diff = out["pdm"] - out["kirchhoff"]
    return SlopeBins(output, edges, 0.5 * (edges[:-1] + edges[1:]), ("up", "down", "all"), n,
                     out["kirchhoff"], out["pdm"], out["spread"], out["lo"], out["hi"], diff,
                     diff / np.abs(out["kirchhoff"]), float(np.asarray(slopes.eem)[j]),
                     int(min_samples))


def _rms(r) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(r, float) ** 2, axis=0))


def stall_study(data, config: FitConfig = STALL_CONFIG, aircraft: Aircraft = ATTAS, *,
                estimates: Mapping | None = None, progress: bool = False, name: str = "stall",
                dtype=None) -> StallStudy:
    """The PDM through the stall on Kirchhoff's data (:func:`aeroderiv_jax.oem.stall_data` /
    :func:`~aeroderiv_jax.oem.stall_data_from_record`, static: no states).

    Trains ``config``'s networks (inputs must include alpha) on :func:`stall_flight`, fits
    Kirchhoff's static model by output error (unless ``estimates`` gives its parameters, e.g.
    the truth of a :func:`kirchhoff_twin`) and the EEM on (1, the network's inputs), and
    returns the three slopes at every sample with the residual RMS of each fit
    (:class:`StallStudy`)."""
    from .. import oem as O
    from ..eem import eem
    from ..nn import predict_batch

    if "alpha" not in config.inputs:
        raise AeroderivError(f"stall_study: the network's inputs {config.inputs} have no alpha")
    flight = stall_flight(data, aircraft, name=name)
    model = O.stall_kirchhoff(aircraft)
    oem_res = None
    if estimates is None:
        oem_res = O.oem(model, data)
        estimates = dict(oem_res.estimates)
    estimates = {k: float(estimates[k]) for k in model.params}
    fit = fit_flight(flight, config, progress=progress, dtype=dtype)
    outputs = tuple(config.outputs)
    K_all = kirchhoff_slopes(model, estimates, data)
    koff = [_K_OUTPUTS.index(c) if c in _K_OUTPUTS else None for c in outputs]
    K = np.stack([K_all[:, i] if i is not None else np.full(K_all.shape[0], np.nan) for i in koff], -1)
    lin = eem(flight, outputs, config.inputs, excitation_reference=None)
    ia = lin.params.index("alpha")
    slopes = StallSlopes(
        alpha=np.asarray(flight["alpha"]), alphadot=np.asarray(flight["alphadot"]),
        upstroke=np.asarray(flight["alphadot"]) >= 0, outputs=outputs,
        pdm=pdm_alpha_slopes(fit), ok=np.asarray(fit.ok, bool), kirchhoff=K,
        eem=np.asarray(lin.theta)[:, ia],
    )
    ok = slopes.ok
    pred = np.asarray(jax.vmap(lambda p: predict_batch(fit.model.replace(params=p), fit.X))(
        fit.model.params))                                   # (seeds, samples, outputs)
    y_k = np.asarray(O.simulate_outputs(model, data, estimates)).reshape(K_all.shape)
    Y = np.asarray(fit.Y)
    rms = {
        "pdm": dict(zip(outputs, np.sqrt(np.mean((Y[None] - pred[ok]) ** 2, axis=1)).mean(axis=0)
                        if ok.any() else np.full(len(outputs), np.nan))),
        "kirchhoff": {c: float(_rms(Y[:, n] - y_k[:, i])) for n, (c, i) in enumerate(zip(outputs, koff))
                      if i is not None},
        "eem": dict(zip(outputs, _rms(lin.residuals))),
    }
    rms = {m: {c: float(v) for c, v in d.items()} for m, d in rms.items()}
    return StallStudy(slopes, flight, fit, estimates, oem_res, lin, rms)
