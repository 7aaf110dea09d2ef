"""What a reproduction is asked (:class:`ReproduceConfig`) and what it gives back
(:class:`Reproduction`), with the names both use: the preprocessing chains, Table 1's
checkpoints, the least number of noise draws."""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

from .._errors import AeroderivError
from ..flight import FlightData

__all__ = ["CHAINS", "other_chain", "check_chain", "TABLE1_CHECKPOINTS", "MIN_NOISE_DRAWS",
           "ReproduceConfig", "Reproduction"]

#: The coefficient preprocessing chains (see :func:`aeroderiv_jax.flight.coefficients_from_raw`).
CHAINS = ("paper", "matched")

#: The iterations at which Table 1 reads the training cost.
TABLE1_CHECKPOINTS = (1, 500, 5000, 15000)

#: The fewest noise draws the twin's noise floor is estimated from (see :func:`noise_sigmas`).
MIN_NOISE_DRAWS = 8


def other_chain(chain: str) -> str:
    """The preprocessing chain that is not ``chain``."""
    if chain not in CHAINS:
        raise AeroderivError(f"unknown preprocessing chain {chain!r} (one of {', '.join(CHAINS)})")
    return CHAINS[1 - CHAINS.index(chain)]


def check_chain(flight: FlightData, chain: str, what: str) -> None:
    """A flight that says which chain made it must say ``chain`` (a record from elsewhere may not say)."""
    said = flight.meta.get("preprocessing", {}).get("chain") if isinstance(flight.meta, dict) else None
    if said is not None and said != chain:
        raise AeroderivError(f"{what} ({flight.name}) went through the {said!r} chain, but the "
                             f"reproduction expects {chain!r} there")


@dataclasses.dataclass(frozen=True)
class ReproduceConfig:
    """The reproduction's settings: ``seeds`` initialisations (from ``seed``) of the paper's
    networks trained ``iterations`` SCG iterations; Table 1's runs ``table1_iterations`` long
    (0 skips them), gradient descent with ``gd_learning_rate`` and ``gd_momentum``; snapshots
    every ``keep_every`` iterations (Figs. 4-5); ``joint``: the joint 5-13-3 network beside;
    ``chain`` the preprocessing chain, the other one fitted with ``compare_seeds`` seeds;
    ``noise_draws`` of the twin's noise floor (0 or at least :data:`MIN_NOISE_DRAWS`); ``oem``:
    Table 2's OEM column beside (``lateral_6dof`` on the Ail and Rud manoeuvres, when
    :func:`run_reproduction` is given their measured states); ``neural_oe_iterations``: when
    positive, Table 2's neural output-error column beside (the PDM networks then trained that
    many SCG iterations by output error on the same manoeuvres; 0, the default, skips it)."""

    seeds: int = 5
    seed: int = 0
    iterations: int = 3000
    table1_iterations: int = 15000
    gd_learning_rate: float = 0.1
    gd_momentum: float = 0.9
    keep_every: int = 25
    joint: bool = True
    chain: str = "paper"
    compare_seeds: int = 2
    noise_draws: int = 16
    oem: bool = True
    neural_oe_iterations: int = 0

    def __post_init__(self):
        if self.chain not in CHAINS:
            raise AeroderivError(f"ReproduceConfig: chain must be one of {', '.join(CHAINS)}, got {self.chain!r}")
        if self.compare_seeds < 0:
            raise AeroderivError(f"ReproduceConfig: compare_seeds must be >= 0, got {self.compare_seeds}")
        n = self.neural_oe_iterations
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise AeroderivError(f"ReproduceConfig: neural_oe_iterations must be an integer >= 0, got {n!r}")
        if self.noise_draws != 0 and self.noise_draws < MIN_NOISE_DRAWS:
            raise AeroderivError(f"ReproduceConfig: noise_draws must be 0 or at least {MIN_NOISE_DRAWS}, "
                                 f"got {self.noise_draws}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class Reproduction:
    """Everything the reproduction computed (arrays stay NumPy; tables are JSON-ready dicts)."""

    config: ReproduceConfig
    flight_name: str
    t: Float[np.ndarray, " samples"]
    X: Float[np.ndarray, "samples inputs"]
    Y: Float[np.ndarray, "samples outputs"]
    inputs: tuple
    outputs: tuple
    table1: dict
    table1_histories: dict
    table2: dict
    per_seed: dict
    joint: dict | None
    seed_spread: dict
    pdm_samples: Float[np.ndarray, "seeds samples outputs inputs"]
    predicted: Float[np.ndarray, "samples outputs"]  # seed-mean network output
    recon_pdm: Float[np.ndarray, "samples outputs"]
    recon_eem: Float[np.ndarray, "samples outputs"]
    rms_iters: np.ndarray
    rms_history: Float[np.ndarray, "snapshots seeds outputs inputs"]
    avg_history: Float[np.ndarray, "snapshots seeds outputs inputs"]
    train_info: dict
    timings: dict
    model: object
    truth: dict | None = None

    @property
    def t_plot(self) -> Float[np.ndarray, " samples"]:
        """Sample time of the joined records (dt times the sample index), for the figures."""
        dt = float(np.median(np.diff(self.t))) if self.t.size > 1 else 1.0
        return np.arange(self.t.size) * dt
