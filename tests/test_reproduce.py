"""The paper's Table 2 PDM column and Table 1's shape, reproduced on the real ATTAS records.

Two seeds of the paper's three 5-1-13-1 networks, 3000 SCG iterations (the default reading
point), against the printed values: AVG within 0.5% for |value| >= 0.04 (PDM and delta), PDM RSTD
within 0.1 point, for every seed; SCG below gradient descent at Table 1's checkpoints 1 and 500.
Table 2's OEM column (output error beside PDM, delta and EEM): on the twin and on the real records.
"""

import dataclasses

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax.paper import PDM_RSTD_BY_OUTPUT, TABLE2_PDM


@pytest.mark.slow
@pytest.mark.real_data
def test_table2_pdm_column_on_real_data(attas_path):
    from aeroderiv_jax.flight import load_paper_flight
    from aeroderiv_jax.reproduce import ReproduceConfig, paper_checks, run_reproduction

    flight = load_paper_flight(attas_path)
    cfg = ReproduceConfig(seeds=2, iterations=3000, table1_iterations=500, keep_every=500, joint=False)
    rep = run_reproduction(flight, cfg, log=lambda s: None)
    acc = paper_checks(rep, real=True)
    failed = [c for c in acc["checks"] if not c["ok"]]
    assert not failed, failed
    # the checks cover every printed derivative of |value| >= 0.04, both methods, both seeds
    n_big = sum(1 for v in TABLE2_PDM.values() if v["rstd_pct"] and abs(v["avg"]) >= 0.04)
    assert acc["n_checks"] >= n_big * (2 + 1 + 2)
    # the paper's pattern: one RSTD per output, and it is the printed one
    for o, (lo_hi) in rep.train_info["rstd_pattern"].items():
        assert lo_hi["max"] - lo_hi["min"] < 0.05
        assert abs(0.5 * (lo_hi["max"] + lo_hi["min"]) - PDM_RSTD_BY_OUTPUT[o]) <= 0.1
    assert rep.table1["SCG"]["1"] < rep.table1["GD"]["1"]
    assert rep.table1["SCG"]["500"] < rep.table1["GD"]["500"]
    assert np.isfinite(rep.rms_history).all()


def test_noise_bound_is_students_t_with_a_bonferroni_share():
    from scipy.stats import norm

    from aeroderiv_jax.reproduce import noise_sigmas

    # many draws: the normal quantile of a 5% family-wise two-sided test over 13 derivatives
    assert abs(noise_sigmas(10**7, 13) - norm.ppf(1 - 0.05 / 26)) < 1e-3
    # fewer draws: a wider bound (sigma itself is uncertain), and sqrt(1 + 1/K) for a new draw
    assert noise_sigmas(8) > noise_sigmas(16) > noise_sigmas(64) > norm.ppf(1 - 0.05 / 26)
    assert 3.5 < noise_sigmas(16) < 3.8


@pytest.mark.slow
def test_the_chain_is_named_and_checked(tmp_path):
    """--chain matched on the twin: the other chain is the paper's, every label says so, and a
    flight from the wrong chain is refused."""
    from aeroderiv_jax import AeroderivError
    from aeroderiv_jax.reproduce import ReproduceConfig, paper_checks, run_reproduction, twin_flights

    tw = twin_flights(0, chain="matched")
    assert tw["flight"].meta["preprocessing"]["chain"] == "matched"
    assert tw["other"].meta["preprocessing"]["chain"] == "paper"
    cfg = ReproduceConfig(seeds=1, iterations=5, table1_iterations=0, joint=False, chain="matched",
                          compare_seeds=1, noise_draws=0)
    keys = ("CY_beta", "Cl_p")
    floor = {"draws": 8, "paper": {k: {"mean_pct": 0.0, "std_pct": 0.5} for k in keys},
             "matched": {k: {"mean_pct": 0.0, "std_pct": 0.0} for k in keys}}
    rep = run_reproduction(tw["flight"], cfg, truth=tw["truth"], other_flight=tw["other"],
                           noise_floor=floor, log=lambda s: None)
    assert "PDM_paper_chain" in rep.table2 and "EEM_paper_chain" in rep.table2
    names = [c["check"] for c in paper_checks(rep, real=False)["checks"]]
    assert sum(n.startswith("PDM (raw-sensor path, matched chain)") and n.endswith("of truth") for n in names) == 13
    assert sum(n.startswith("PDM (raw-sensor path, paper chain)") and n.endswith("of truth") for n in names) == 13
    # the noise bound only where sigma is known and positive (a zero sigma is skipped, not divided by)
    bound = [n for n in names if n.endswith("noise bound")]
    assert sorted(bound) == sorted(f"PDM (raw-sensor path, paper chain) {k} within 1% of truth or the noise bound"
                                   for k in keys)
    with pytest.raises(AeroderivError, match="'paper' chain"):
        run_reproduction(tw["other"], cfg, log=lambda s: None)
    with pytest.raises(AeroderivError, match="chain must be one of"):
        ReproduceConfig(chain="smoothed")
    with pytest.raises(AeroderivError, match="noise_draws"):
        ReproduceConfig(noise_draws=3)


def test_no_oem_option():
    """--no-oem is an option of reproduce; without it the OEM column is on."""
    from aeroderiv_jax.cli import build_parser

    p = build_parser()
    assert p.parse_args(["reproduce"]).no_oem is False
    assert p.parse_args(["reproduce", "--no-oem"]).no_oem is True


NOE_ITERS = 4


@pytest.fixture(scope="module")
def twin_with_oem():
    """A short reproduction on the twin with the OEM and neural output-error columns (2 seeds), and
    one with both switched off."""
    from aeroderiv_jax.reproduce import ReproduceConfig, reproduction_flights, run_reproduction

    fl = reproduction_flights(None, noise_draws=0, log=lambda s: None)
    cfg = ReproduceConfig(seeds=2, iterations=5, table1_iterations=0, joint=False, compare_seeds=0,
                          noise_draws=0, neural_oe_iterations=NOE_ITERS)
    rep = run_reproduction(fl.flight, cfg, truth=fl.truth, oem_flight=fl.oem, log=lambda s: None)
    off = run_reproduction(fl.flight, dataclasses.replace(cfg, oem=False, neural_oe_iterations=0),
                           truth=fl.truth, oem_flight=fl.oem, log=lambda s: None)
    return fl, rep, off


@pytest.mark.slow
def test_oem_column_on_the_twin(twin_with_oem, tmp_path):
    """Table 2's OEM column: every lateral key with its estimate, bound and the bound's RSTD; the
    fit's status and verdict; its seconds in the timings; the paper checks as without it; the
    files carry it."""
    import json

    from aeroderiv_jax._keys import lateral_keys
    from aeroderiv_jax.aircraft import ATTAS
    from aeroderiv_jax.reproduce import paper_checks, write_reproduction

    fl, rep, off = twin_with_oem
    oem, fit = rep.table2["OEM"], rep.table2["OEM_fit"]
    assert list(oem) == list(lateral_keys())
    for k, e in oem.items():
        assert e["crb"] > 0 and np.isfinite(e["avg"]) and e["crb_colored"] > 0, k
        assert e["rstd_pct"] == pytest.approx(100 * e["crb"] / abs(e["avg"]), rel=1e-12)
        assert e["crb_input_noise"] >= e["crb"], k  # the inputs' noise only adds
    # the inputs' noise levels are read off the twin's inputs: the controls' as the twin draws them
    assert fit["input_noise"]["da"] == pytest.approx(0.008 * np.pi / 180, rel=0.1)
    assert fit["input_noise"]["dr"] == pytest.approx(0.015 * np.pi / 180, rel=0.1)
    assert fit["status"] == "CONVERGED" and fit["success"] is True and fit["verdict"].startswith("converged")
    assert fit["segments"] == ["Ail (segment 1)", "Rud (segment 2)"]
    assert rep.timings["oem_seconds"] >= rep.timings["oem_compile_seconds"] >= 0
    assert "seconds" not in fit and "compile_seconds" not in fit  # timings stay out of the table
    # the OEM is a measurement: the paper checks are those of the run without it
    assert "OEM" not in off.table2 and "oem_seconds" not in off.timings
    assert paper_checks(rep, real=False) == paper_checks(dataclasses.replace(
        rep, table2={k: v for k, v in rep.table2.items() if not k.startswith("OEM")}), real=False)
    write_reproduction(rep, tmp_path, real=False, provenance={}, aircraft=ATTAS)
    t2 = json.loads((tmp_path / "table2.json").read_text())
    assert t2["OEM"]["Cl_p"]["avg"] == oem["Cl_p"]["avg"] and t2["OEM_fit"]["verdict"] == fit["verdict"]
    md = (tmp_path / "table2.md").read_text()
    assert "| OEM AVG | OEM RSTD % |" in md and "not an RSTD over samples" in md
    report = (tmp_path / "report.md").read_text()
    assert "## Output error (OEM)" in report and "oem_seconds" in report
    assert "OEM error %" in report  # the OEM beside the others against the truth


@pytest.mark.slow
def test_neural_oe_column_on_the_twin(twin_with_oem, tmp_path):
    """Table 2's neural output-error column: the PDM column's networks trained by output error;
    its start is the PDM column (the same networks read off at the same samples: at 0 iterations
    it would be that column), every seed's J fell, the seeds' spread beside; in the files; the
    paper checks as without it; off by default and refused with a bad count."""
    import json

    from aeroderiv_jax._keys import lateral_keys
    from aeroderiv_jax.aircraft import ATTAS
    from aeroderiv_jax.neural_oem import NeuralOemConfig, neural_oem_tables, train_output_error
    from aeroderiv_jax.oem import lateral_6dof_data
    from aeroderiv_jax.reproduce import ReproduceConfig, paper_checks, write_reproduction
    from aeroderiv_jax.reproduce._oem import oem_segments

    fl, rep, off = twin_with_oem
    noe, seeds, fit = rep.table2["neural_OE"], rep.table2["neural_OE_seeds"], rep.table2["neural_OE_fit"]
    assert list(noe) == list(lateral_keys()) and list(seeds) == list(lateral_keys())
    assert len(fit["cost"]) == 2 and all(c < s for c, s in zip(fit["cost"], fit["start_cost"]))
    assert fit["iterations"] == [NOE_ITERS, NOE_ITERS] and all(fit["ok"])
    assert fit["segments"] == ["Ail (segment 1)", "Rud (segment 2)"]
    # the same training by hand: the column is its PDM at the reproduction's samples
    data = lateral_6dof_data(fl.oem, ATTAS, segments=oem_segments(fl.oem), ay="sensor")
    res = train_output_error(rep.model, data, ATTAS, NeuralOemConfig(iterations=NOE_ITERS, ay="sensor"))
    ref = neural_oem_tables(res, rep.X)["PDM"]
    for k in noe:
        assert noe[k]["avg"] == pytest.approx(ref[k]["avg"], rel=1e-9, abs=1e-12), k
    # and the start read off the same way is the PDM column itself (the derivatives; the constants
    # are the network's prediction less the derivative terms, the PDM column's the measured
    # coefficients')
    start = neural_oem_tables(res, rep.X, model=res.start)["PDM"]
    for k in [k for k in noe if not k.endswith("_0")]:
        assert start[k]["avg"] == pytest.approx(rep.table2["PDM"][k]["avg"], rel=1e-9, abs=1e-12), k
    assert rep.timings["neural_oe_seconds"] >= rep.timings["neural_oe_compile_seconds"] >= 0
    assert "neural_OE" not in off.table2 and "neural_oe_seconds" not in off.timings
    assert paper_checks(rep, real=False) == paper_checks(dataclasses.replace(
        rep, table2={k: v for k, v in rep.table2.items() if not k.startswith(("OEM", "neural_OE"))}),
        real=False)
    write_reproduction(rep, tmp_path, real=False, provenance={}, aircraft=ATTAS)
    t2 = json.loads((tmp_path / "table2.json").read_text())
    assert t2["neural_OE"]["Cl_p"]["avg"] == noe["Cl_p"]["avg"] and t2["neural_OE_fit"]["cost"] == fit["cost"]
    md = (tmp_path / "table2.md").read_text()
    assert "| neural OE AVG | neural OE RSTD % |" in md and f"trained {NOE_ITERS} SCG iterations" in md
    assert "neural OE error %" in (tmp_path / "report.md").read_text()
    assert ReproduceConfig().neural_oe_iterations == 0
    with pytest.raises(AeroderivError, match="neural_oe_iterations"):
        ReproduceConfig(neural_oe_iterations=-1)


@pytest.mark.slow
@pytest.mark.real_data
def test_oem_column_on_real_data(attas_path):
    """The OEM column on the paper's Ail1 and Rud1 records: a converged, good fit, all 18 keys
    with positive bounds, fitted to the unsmoothed measured states."""
    from aeroderiv_jax._keys import lateral_keys
    from aeroderiv_jax.aircraft import ATTAS
    from aeroderiv_jax.reproduce import oem_column, reproduction_flights

    fl = reproduction_flights(attas_path, log=lambda s: None)
    assert fl.oem.meta["oem_data"] == "measured states"
    # beta is the noseboom's carried to the CG, not the chain's smoothed one
    assert np.max(np.abs(fl.oem["beta"] - fl.flight["beta"])) > 0
    assert np.array_equal(fl.oem["phi"], fl.flight["phi"])
    table, fit, _ = oem_column(fl.oem, ATTAS)
    assert fit["status"] == "CONVERGED" and fit["success"] and fit["fit_quality"] == "good", fit["verdict"]
    assert fit["segments"] == ["Ail (segment 1)", "Rud (segment 2)"] and fit["samples"] == 751 + 751
    assert list(table) == list(lateral_keys())
    assert all(e["crb"] > 0 and np.isfinite(e["avg"]) for e in table.values())
