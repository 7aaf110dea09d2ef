"""Multi-seed studies: N initialisations trained in one jitted, vmapped call, the seed axis sharded.

The paper averages derivatives "computed for different sets of initial weights at different data
points". A study trains ``len(keys)`` seeds of the same architecture on one flight (with the
paper's architecture, one 5 -> 1 -> 13 -> 1 network per output, so seeds x outputs networks)
and puts the spread over the seeds beside the spread over the samples:

* **one call**: every seed (and output) is a member of a ``jax.vmap``-ed ``lax.while_loop`` of
  the training algorithm (SCG of Sec. II.C by default, :func:`aeroderiv_jax.train.scg_step`);
  each member carries its own status, so a seed that goes NaN stops alone and is reported
  (:attr:`StudyResult.failures`), never fatal to the batch;
* **scale-out on JAX's own machinery**: the seed axis is an array axis sharded over a
  ``jax.sharding.Mesh`` (axis name ``"seeds"``, :func:`seed_mesh`) with ``jax.shard_map``: one CPU,
  several host devices (``XLA_FLAGS=--xla_force_host_platform_device_count=N``), GPUs, or the
  global devices of several hosts after ``jax.distributed.initialize()``; arrays enter through
  ``jax.make_array_from_callback`` and results leave through
  ``multihost_utils.process_allgather``, so every process holds the whole result. Each device
  runs its own seeds' while loops with no per-iteration communication; the numbers do not
  depend on the number of devices;
* **statistics over seeds beside statistics over samples** (:func:`seed_statistics`): per seed,
  Eq. 25 over the samples; the seeds' sample averages with their AVG, RSTD and percentile
  bands; both pooled; and at every sample the band over the seeds.

What bounds the throughput on a CPU (measured in ``benchmarks/bench_study.py``): the work is
element-wise - the tanh of Eq. 8 over samples x hidden units and the passes of the backward
sweep over the same arrays - not the matrix products, whose inner dimensions are 1 to 16.
Batching the seeds therefore buys no arithmetic; worse, a vmap over all seeds at once makes every
element-wise pass stream (seeds x outputs x samples x hidden) arrays through the shared cache
instead of the core's own. Three things move it: (1) the **fused kernel** (``kernel="fused"``,
:func:`fused_cost`): Eq. 15 with a hand-written backward sweep on samples-minor arrays
(contiguous samples, the tiny inner products unrolled into the element-wise loops, tanh
evaluated once per forward pass and its derivative taken from the stored activation as
(lambda/2)(1 - f^2)); (2) **cache-sized seed blocks** (``block``): on a CPU each device loops
(``lax.map``) over blocks of seeds and vmaps within a block, so a block's activations stay in
the core's cache; on a GPU one block holds every seed; (3) **both cores**: the seed axis sharded
over host devices. float32 (``dtype="float32"``) halves the bytes of every pass again.

Modules: ``_config`` (:class:`StudyConfig`, the seed mesh), ``_programs`` (the compiled, blocked,
sharded programs of the shared training driver), ``_run`` (:func:`study`), ``_result`` (the
record, ok and failed seeds), ``_stats`` (:func:`seed_statistics`), ``_summary`` (JSON),
``_figures``. :func:`aeroderiv_jax.fitting.fit_flight` runs its scg and gd fits through
:func:`study`.
"""

from ..fitting import init_study_params as init_study_params
from ..fitting import seed_keys as seed_keys
from ..nn import fused_cost as fused_cost
from ._config import KERNELS as KERNELS
from ._config import METHODS as METHODS
from ._config import SEED_AXIS as SEED_AXIS
from ._config import StudyConfig as StudyConfig
from ._config import seed_mesh as seed_mesh
from ._figures import fig_seed_bands as fig_seed_bands
from ._figures import fig_seed_spread as fig_seed_spread
from ._figures import fig_study_costs as fig_study_costs
from ._result import FAILED_STATUSES as FAILED_STATUSES
from ._result import StudyResult as StudyResult
from ._run import study as study
from ._stats import SeedStats as SeedStats
from ._stats import seed_statistics as seed_statistics
from ._summary import study_json as study_json
from ._summary import study_summary as study_summary

__all__ = [
    "StudyConfig",
    "StudyResult",
    "SeedStats",
    "study",
    "seed_keys",
    "seed_mesh",
    "init_study_params",
    "fused_cost",
    "seed_statistics",
    "study_summary",
    "study_json",
    "fig_seed_spread",
    "fig_seed_bands",
    "fig_study_costs",
    "METHODS",
    "KERNELS",
    "SEED_AXIS",
    "FAILED_STATUSES",
]
