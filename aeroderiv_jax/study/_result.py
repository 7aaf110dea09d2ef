"""The record of a study (:class:`StudyResult`) and which of its seeds failed, and why."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..nn import Model
from ..train import FAILED_STATUSES, Status, status_failed, status_message, status_ok
from ._config import StudyConfig
from ._stats import SeedStats

__all__ = ["StudyResult", "FAILED_STATUSES", "seed_ok", "seed_failed", "failures"]


@dataclasses.dataclass
class StudyResult:
    """A multi-seed study: the trained model (params with a leading seed axis), a status per
    seed and network, cost histories, timings, and the statistics over seeds and samples.

    ``status``, ``cost``, ``iterations``, ``n_fun``, ``n_grad``: (seeds,) for a joint network,
    (seeds, outputs) per output; ``history`` (..., iterations + 1), NaN after a member's end;
    ``ok`` (seeds,) True where every network of the seed is ok
    (:func:`aeroderiv_jax.train.status_ok`: a normal end or INTERRUPTED, not one of
    :data:`FAILED_STATUSES`) with a finite cost; ``failures`` one dict per failed seed;
    ``stats`` the :class:`SeedStats` of the ok seeds (None when none is ok); ``snapshots`` the
    params at ``snapshot_iters`` (leaves (seeds, [outputs,] n_snapshots, ...), NaN after a
    member's end) when the study kept them (``keep_every``), else None.
    """

    model: Model
    status: np.ndarray
    cost: np.ndarray
    iterations: np.ndarray
    history: np.ndarray
    n_fun: np.ndarray
    n_grad: np.ndarray
    ok: np.ndarray
    failures: list
    stats: SeedStats | None
    X: np.ndarray
    Y: np.ndarray
    config: StudyConfig
    layout: str
    sizes: tuple
    keys: np.ndarray
    n_devices: int
    block: int
    compile_seconds: float
    run_seconds: float
    wall_seconds: float
    interrupted: bool = False
    snapshots: Any = None
    snapshot_iters: np.ndarray | None = None

    @property
    def n_seeds(self) -> int:
        return int(self.ok.shape[0])

    @property
    def message(self) -> str:
        return status_message(self.status)

    def seed_model(self, i: int) -> Model:
        """The model of seed ``i`` (no seed axis)."""
        from ..nn import seed_slice

        return seed_slice(self.model, i)


def _network_ok(status, cost) -> np.ndarray:
    return status_ok(status) & np.isfinite(cost)


def seed_ok(status, cost, layout: str) -> np.ndarray:
    """(seeds,) True where every network of the seed is ok: :func:`aeroderiv_jax.train.status_ok`
    (a normal end or INTERRUPTED) and a finite final cost."""
    good = _network_ok(status, cost)
    return good.all(axis=1) if layout == "per_output" else good


def seed_failed(status, cost, layout: str) -> np.ndarray:
    """(seeds,) True where a network of the seed failed (:func:`aeroderiv_jax.train.status_failed`)
    or has a non-finite cost: what a running study counts as failed so far."""
    bad = status_failed(status) | ~np.isfinite(cost)
    return bad.any(axis=1) if layout == "per_output" else bad


def failures(status, cost, layout: str, outputs) -> list[dict]:
    """One dict per seed that is not ok: its index, the status name of its first failed network,
    the networks (outputs) that failed, and the status message."""
    out = []
    for i in np.flatnonzero(~seed_ok(status, cost, layout)):
        st = np.atleast_1d(status[i])
        bad = ~_network_ok(st, np.atleast_1d(cost[i]))
        which = [outputs[j] for j in np.flatnonzero(bad)] if layout == "per_output" else list(outputs)
        code = int(st[bad][0]) if bad.any() else int(st[0])
        try:
            name = Status(code).name
        except ValueError:
            name = f"code {code}"
        out.append({"seed": int(i), "status": name, "networks": which,
                    "message": status_message(code) if status_failed(code)
                    else "non-finite final cost"})
    return out
