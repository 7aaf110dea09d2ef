"""An unstable aircraft with a known truth, flown in closed loop: the twin of FVSysID's record.

FVSysID's ``unStabAC_sim.asc`` is noise-free and its truth lists only Z_w, Z_q, M_w, M_q. The
twin here (:func:`closed_loop_twin`) is the same short period (:mod:`aeroderiv_jax.oem._unstable`,
u0 = 44.5695 m/s, open-loop eigenvalues +0.693 and -5.825), with the control derivatives set to
Z_de = -6.2632, M_de = -12.7687 (FVSysID's regression estimates on the record, TC06), flown by a
stabilising feedback from the vertical speed,

    de = dplt + k_w w    (k_w = 0.02 rad per m/s: closed-loop eigenvalues -2.63 +- 0.72 j),

so that the surface the model sees follows the states (the real difficulty of identifying an
unstable aircraft: a regression on de partly regresses on w). The pilot command dplt is a
sequence of 3-2-1-1 multisteps and doublets whose steps are smoothed over ``ramp`` seconds (an
actuator's rate limit). The feedback acts inside the integration (the project's one RK4,
:func:`aeroderiv_jax.oem.simulate_segment`), not at the samples. Sensors: w, q, az and de with
Gaussian noise of the ATTAS levels (:data:`aeroderiv_jax.sim.ATTAS_NOISE`: w from the noseboom's
alpha times u0, q from the pitch-rate gyro, az from the accelerometer, de from the elevator
position), white, from a seeded NumPy generator.

Why 50 Hz and smooth steps (measured, noise-free, least squares of qdot on w, q, de): the PDM and
the EEM need qdot from the measured q by numerical differentiation, and at FVSysID's 20 Hz with
steps smoothed over 0.3 s the 8-point difference leaves M_w, M_q, M_de 1.8-2.8% too small
(Spencer smoothing first: 17-29%); at 50 Hz with 0.6 s ramps 0.13-0.19% (smoothed: 0.35-0.55%).
The output-error method integrates instead and sees none of it. The defaults (90 s, 0.06 rad
steps over 1 s ramps) leave the noise-free chain 0.12-0.17% low (the 8-point difference alone
0.04-0.08%; measured on 20 s with 0.02 rad steps: on a linear aircraft the bias depends on the
ramps, not on the size of the steps).

The PDM's network (:data:`CLOSED_LOOP_CONFIG`): the paper's single-neuron structure per target
(3 -> 1 -> 13 -> 1), 10000 SCG iterations. Measured on draw 1 (3 network seeds, the 8-point
difference): within 0.75% of the truth for all six; at 3000 iterations Z_q and Z_de are 2.7%
and 1.7% low (az is dominated by Z_w w, and the small terms converge last), a 3 -> 2 -> 1
network 1.2% / 0.9% at 10000, a 3 -> 6 -> 1 network (the record's default,
:data:`~aeroderiv_jax.nonlinear.UNSTABLE_CONFIG`) fits the rate-gyro noise that the
differentiation amplifies and leaves M_w, M_q 7-20% off.
:func:`closed_loop_table` is every method on one such flight.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ..fitting import FitConfig
from ._unstable import UNSTABLE_CONFIG, UnstableTable, unstable_table

__all__ = ["CLOSED_LOOP_TRUTH", "CLOSED_LOOP_GAIN", "CLOSED_LOOP_CONFIG", "closed_loop_twin",
           "closed_loop_eigenvalues", "closed_loop_table", "pilot_command"]

#: the twin's parameters: FVSysID's simulation truth plus its TC06 control derivatives
CLOSED_LOOP_TRUTH = {"Z_w": -1.4249, "Z_q": -1.4768, "Z_de": -6.2632,
                     "M_w": 0.2163, "M_q": -3.7067, "M_de": -12.7687}
#: the feedback gain k_w of de = dplt + k_w w (rad per m/s)
CLOSED_LOOP_GAIN = 0.02
#: the PDM's networks on the twin: the paper's 1 -> 13 structure per target, 3 seeds
CLOSED_LOOP_CONFIG = UNSTABLE_CONFIG.replace(arch="paper", seeds=3, iterations=10000)

#: pilot command steps: (start s, duration s, sign), repeated every 10 s
_STEPS = ((1.0, 0.9, 1), (1.9, 0.6, -1), (2.5, 0.3, 1), (2.8, 0.3, -1),   # 3-2-1-1
          (5.0, 1.0, 1), (6.0, 1.0, -1))                                    # doublet


def _u0() -> float:
    from ..oem._unstable import UNSTABLE_U0

    return UNSTABLE_U0


@functools.lru_cache(maxsize=None)
def _model(gain: float):
    from ..oem._model import OemModel

    u0 = _u0()

    def surface(x, u):
        return u[0] + gain * x[0]

    def state(x, u, th):
        de = surface(x, u)
        return jnp.stack([th["Z_w"] * x[0] + (u0 + th["Z_q"]) * x[1] + th["Z_de"] * de,
                          th["M_w"] * x[0] + th["M_q"] * x[1] + th["M_de"] * de])

    def output(x, u, th):
        de = surface(x, u)
        return jnp.stack([th["Z_w"] * x[0] + th["Z_q"] * x[1] + th["Z_de"] * de, x[0], x[1], de])

    return OemModel("closed_loop_short_period", states=("w", "q"), inputs=("dplt",),
                    outputs=("az", "w", "q", "de"), start=dict(CLOSED_LOOP_TRUTH), state=state,
                    output=output)


def closed_loop_eigenvalues(gain: float = CLOSED_LOOP_GAIN, truth: dict | None = None) -> np.ndarray:
    """Eigenvalues of the closed loop A + B [k_w, 0] (complex)."""
    th = CLOSED_LOOP_TRUTH if truth is None else truth
    A = np.array([[th["Z_w"], _u0() + th["Z_q"]], [th["M_w"], th["M_q"]]])
    B = np.array([th["Z_de"], th["M_de"]])
    return np.linalg.eigvals(A + np.outer(B, [gain, 0.0]))


def pilot_command(t, amplitude: float = 0.06, ramp: float = 1.0) -> np.ndarray:
    """The pilot's command (rad): :data:`_STEPS` every 10 s, steps smoothed by a Hann window of
    ``ramp`` seconds (none for ramp = 0)."""
    t = np.asarray(t, float)
    u = np.zeros_like(t)
    for base in np.arange(0.0, t[-1] + 1e-9, 10.0):
        for t0, d, s in _STEPS:
            u[(t >= base + t0) & (t < base + t0 + d)] += s * amplitude
    dt = float(t[1] - t[0])
    if ramp > 0:
        k = np.hanning(int(round(ramp / dt)) + 2)
        u = np.convolve(u, k / k.sum(), mode="same")
    return u


def closed_loop_twin(seed: int | None = 0, *, duration: float = 90.0, dt: float = 0.02,
                     gain: float = CLOSED_LOOP_GAIN, amplitude: float = 0.06, ramp: float = 1.0,
                     noise_scale: float = 1.0) -> tuple[dict, dict]:
    """A closed-loop flight of the unstable short period (module docstring).

    Returns (channels, truth): channels t, dplt, w, q, de, az (SI; the measured ones noisy unless
    ``seed`` is None or ``noise_scale`` is 0; the exact values as ``<name>_true``), the form that
    :func:`~aeroderiv_jax.nonlinear.unstable_flight`, :func:`~aeroderiv_jax.oem.unstable_data`
    and :func:`~aeroderiv_jax.nonlinear.unstable_table` read; truth: :data:`CLOSED_LOOP_TRUTH`.
    """
    from ..oem._simulate import simulate_segment
    from ..sim._noise import ATTAS_NOISE

    if not (duration > 0 and dt > 0 and duration / dt >= 16):
        raise AeroderivError(f"closed_loop_twin: duration={duration!r}, dt={dt!r}: need at "
                             "least 16 samples")
    if np.any(closed_loop_eigenvalues(gain).real >= 0):
        raise AeroderivError(f"closed_loop_twin: gain={gain!r} does not stabilise the aircraft "
                             f"(closed-loop eigenvalues {np.round(closed_loop_eigenvalues(gain), 3)})")
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt
    dplt = pilot_command(t, amplitude, ramp)
    th = {k: jnp.asarray(v) for k, v in CLOSED_LOOP_TRUTH.items()}
    y = np.asarray(simulate_segment(_model(float(gain)), th, jnp.zeros(2), jnp.asarray(dplt[:, None]), dt))
    out = {"t": t, "dplt": dplt}
    std = ATTAS_NOISE.std
    sigma = {"az": std["az_acc"], "w": std["alpha_nb"] * _u0(), "q": std["q"], "de": std["de"]}
    rng = np.random.default_rng(seed) if seed is not None else None
    for i, c in enumerate(("az", "w", "q", "de")):
        out[c + "_true"] = y[:, i].copy()
        e = rng.standard_normal(n) * sigma[c] * noise_scale if rng is not None else 0.0
        out[c] = y[:, i] + e
    return out, dict(CLOSED_LOOP_TRUTH)


def closed_loop_table(seed: int = 0, *, config: FitConfig = CLOSED_LOOP_CONFIG,
                      differentiation: str = "plain", oem_methods=("plain", "stabilized"),
                      progress: bool = False, **twin) -> tuple[UnstableTable, dict]:
    """Every method on one closed-loop flight (:func:`closed_loop_twin` with ``seed`` and
    ``twin``'s options): the PDM and the EEM on (az, qdot) with qdot by ``differentiation``,
    then ``oem_methods``, beside :data:`CLOSED_LOOP_TRUTH`. Returns the table and the channels."""
    channels, truth = closed_loop_twin(seed, **twin)
    table, _ = unstable_table(channels, targets=("az",), differentiation=(differentiation,),
                              config=config, oem_methods=oem_methods, truth=truth,
                              progress=progress)
    return table, channels
