"""The flights a reproduction runs on: the real ATTAS records through both preprocessing chains,
or the simulated twin in every form (raw sensors, both chains, exact CG channels, its truth)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from ..flight import FlightData
from ._config import other_chain
from ._noise import twin_noise_floor

__all__ = ["simulated_twin", "twin_flights", "ReproductionFlights", "reproduction_flights"]


def simulated_twin(seed: int = 0, *, with_exact: bool = False, chain: str = "paper"):
    """The embedded default: the ATTAS twin flown through the paper's 85 s of manoeuvres.

    The simulator writes raw sensor signals (noseboom flow angles and airspeed, accelerometer,
    biased noisy rates); they go through the same coefficient chain as the real records (bias
    removal with the simulated biases, noseboom and accelerometer transfer, smoothing,
    differentiation, thrust removal; ``chain`` as in :func:`coefficients_from_raw`). Returns the
    processed flight and the known truth, and with ``with_exact`` also the simulator's exact CG
    channels (regressors from the true states, coefficients without preprocessing) as a third
    item.
    """
    tw = twin_flights(seed, chain=chain, other=False)
    if not with_exact:
        return tw["flight"], tw["truth"]
    return tw["flight"], tw["truth"], tw["exact"]


def twin_flights(seed: int = 0, *, chain: str = "paper", other: bool = True) -> dict:
    """One simulated twin flight in every form the reproduction uses: ``raw`` (the simulator's
    sensor signals), ``flight`` (through ``chain``), ``other`` (through the other chain; only
    with ``other``), ``exact`` (the exact CG channels) and ``truth`` (the derivative dict)."""
    from ..aircraft import ATTAS
    from ..flight import coefficients_from_raw
    from ..sim import simulate_flight

    raw = simulate_flight(ATTAS, seed=seed, name="ATTAS twin (simulated)")
    out = {"raw": raw, "truth": dict(raw.meta["truth"])}
    for key, c in (("flight", chain), ("other", other_chain(chain)))[: 2 if other else 1]:
        out[key] = coefficients_from_raw(raw, ATTAS, chain=c)
        out[key].name = raw.name + ("" if c == "paper" else f", {c} chain")
    exact = raw.with_channels(**{k: raw[f"{k}_true"] for k in ("da", "dr") if f"{k}_true" in raw})
    exact.name = raw.name + ", exact CG channels"
    out["exact"] = exact
    return out


@dataclasses.dataclass
class ReproductionFlights:
    """What :func:`run_reproduction` is given: ``flight`` (through ``chain``), ``other`` (the same
    records through the other chain), on the twin its ``truth``, ``exact`` CG channels and
    ``noise_floor`` (:func:`twin_noise_floor`, or None); ``real``: the ATTAS records;
    ``inputs``: the files read (none for the twin); ``oem``: the measured states the OEM column
    is fitted to (:func:`~aeroderiv_jax.reproduce._oem.measured_states_flight`), None without
    the OEM."""

    flight: FlightData
    other: FlightData
    real: bool
    truth: dict | None = None
    exact: FlightData | None = None
    noise_floor: dict | None = None
    inputs: list = dataclasses.field(default_factory=list)
    oem: FlightData | None = None


def reproduction_flights(attas: str | Path | None = None, *, chain: str = "paper", sim_seed: int = 0,
                         noise_draws: int = 16, oem: bool = True,
                         log: Callable[[str], None] = print) -> ReproductionFlights:
    """The real records in the folder ``attas`` (fAttasElv1.mat, fAttasAil1.mat, fAttasRud1.mat)
    through both chains or, without ``attas``, the twin of noise seed ``sim_seed`` and its noise
    floor over ``noise_draws`` other draws (seeds ``sim_seed + 1`` on; 0 skips it); with ``oem``
    also the measured states of the same records for the OEM column."""
    from ..aircraft import ATTAS
    from ._oem import measured_states_flight

    if attas is not None:
        from ..flight import load_paper_flight
        from ..flight._readers import PAPER_FILES, attas_dir, read_attas

        d = attas_dir(attas)
        log(f"reading the ATTAS records in {d} ({chain} preprocessing chain)")
        flight = load_paper_flight(d, chain=chain)
        oem_flight = (measured_states_flight(read_attas([d / f for f in PAPER_FILES]), flight, ATTAS)
                      if oem else None)
        return ReproductionFlights(flight=flight, other=load_paper_flight(d, chain=other_chain(chain)),
                                   real=True, inputs=[d / f for f in PAPER_FILES], oem=oem_flight)
    log(f"simulating the ATTAS twin (seed {sim_seed}) through the raw-sensor path ({chain} preprocessing chain)")
    tw = twin_flights(sim_seed, chain=chain)
    floor = None
    if noise_draws:
        log(f"noise floor: the EEM on {noise_draws} other noise draws of the twin")
        floor = twin_noise_floor(noise_draws, first_seed=sim_seed + 1)
    return ReproductionFlights(flight=tw["flight"], other=tw["other"], real=False, truth=tw["truth"],
                               exact=tw["exact"], noise_floor=floor,
                               oem=measured_states_flight(tw["raw"], tw["flight"], ATTAS) if oem else None)
