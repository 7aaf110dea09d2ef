"""Reports to trust: one standard error per estimate, named with its
covariance; a named term closes a documented share of the gap; sentences whose numbers agree;
channels that barely move are no candidates; joins between manoeuvres are never discrepancies;
what the flight cannot tell apart comes first; everything is checked before any work, and a
flight without theta skips the simulation with one line and goes on.

One in-process CLI run on the suite's small flight (5% coloured noise, theta removed, q*
flattened to its noise level) with a small network; the rest on synthetic data."""

import dataclasses
import math
import re

import numpy as np
import pytest

from aeroderiv_jax import ATTAS
from aeroderiv_jax.discover import DiscoverConfig, add_noise, suite_flight, term, term_sentence
from aeroderiv_jax.discover._checks import (CHANNEL_CORRELATION, MIN_CHANNEL_SNR,
                                            MIN_GAP_REDUCTION, chain_margin, confounded_channels,
                                            screen_channels)
from aeroderiv_jax.discover._records import Baseline, Proposal, Refit
from aeroderiv_jax.discover._forms import candidate_forms
from aeroderiv_jax.discover._select import final_statistics, select_terms
from aeroderiv_jax.discover._windows import diff_noise_std, excess_windows
from aeroderiv_jax.discover._terms import break_change_phrase, linear_baseline
from aeroderiv_jax.discover._workflow import fit_model, locate_disagreement
from aeroderiv_jax.flight import FlightData, coefficients_from_raw, write_csv

from _cli import run_cli

NET = ("--iterations", "150", "--seeds", "1", "--arch", "per_output:6,6")
EFFECT = "Cl_beta_alpha"


@pytest.fixture(scope="module")
def clean_sim():
    return suite_flight(EFFECT, size="small")


def _without(flight, *names, **replace):
    ch = {k: v for k, v in flight.channels.items() if k not in names}
    ch.update(replace)
    return FlightData(flight.t, ch, flight.segments, dict(flight.meta), name=flight.name)


@pytest.fixture(scope="module")
def cli_run(clean_sim, tmp_path_factory):
    """discover on the effect flight without theta, q* flattened to a wander 5 times its own
    noise (std / noise well below MIN_CHANNEL_SNR), --aircraft given."""
    tmp = tmp_path_factory.mktemp("trust")
    f = add_noise(clean_sim, 0.05, 0.5, seed=3)
    rng = np.random.default_rng(0)
    n = f.n_samples
    sig = 1e-5
    flat = 2e-4 + sig * rng.standard_normal(n) + 5 * sig * np.sin(2 * np.pi * f.t / 40.0)
    f = _without(f, "theta", "theta_true", qstar=flat)
    csv = write_csv(tmp / "flight.csv", f, sidecar=True)
    ac = tmp / "attas.json"
    ATTAS.save(ac)
    out = tmp / "out"
    r = run_cli("discover", csv, "--aircraft", ac, "--outputs", "CY,Cl,Cn", "-o", out, *NET)
    assert r.returncode == 0, r.stderr
    import json
    return r, json.loads((out / "report.json").read_text()), (out / "report.md").read_text()


# --- one standard error per estimate ----------------------------------------------------


def _named(rep) -> str:
    """The one term the run names: the hidden Cl_beta_alpha, or Cl_beta_de where the report
    says that alpha and de vary together on this flight. Which of the two wins is decided
    by the last digits (measured: Cl_beta_de with XLA held to AVX, or at its optimisation level
    0), so a test that asserts one of them would depend on the processor's rounding."""
    names = [e["name"] for e in rep["effects"]]
    assert len(names) == 1 and names[0] in (EFFECT, "Cl_beta_de"), names
    if names[0] != EFFECT:
        ch = [x for x in rep["cannot_tell_apart"] if x["kind"] == "channels"]
        assert any(set(x["what"]) == {"alpha", "de"} for x in ch), rep["cannot_tell_apart"]
    return names[0]


_LINE = re.compile(r"\((?P<est>[-+0-9.e]+) \+- (?P<se>[0-9.e+-]+), t = (?P<t>[-+0-9.]+); "
                   r"(?P<cov>[^;]+); closes (?P<gap>[0-9.]+)% of the (?P<c>\w+) gap\)$")


@pytest.mark.slow
def test_one_standard_error_per_estimate_the_one_its_t_uses(cli_run):
    r, rep, md = cli_run
    name = _named(rep)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith(f"  {name}:")]
    assert len(lines) == 1
    for e, ln in zip(rep["effects"], lines):
        s = e["statistic"]
        assert s["t"] == pytest.approx(e["estimate"] / e["std_error"], rel=1e-12)
        assert "prewhitened GLS" in e["covariance"] and "Newey-West" in e["covariance"]
        assert f"AR({s['ar_order']})" in e["covariance"] and f"lag {s['hac_lag']}" in e["covariance"]
        # the least-squares estimate model.json holds comes with its own standard error
        assert set(e["least_squares"]) == {"estimate", "std_error", "covariance"}
        m = _LINE.search(ln)
        assert m, ln
        est, se, t = float(m["est"]), float(m["se"]), float(m["t"])
        # t is the printed estimate over the printed standard error (to their printed digits)
        assert abs(est / se - t) <= 0.006 * abs(t) + 0.05, (est, se, t)
        assert m["cov"] == e["covariance"]
        # report.md states the same numbers and the covariance
        row = next(x for x in md.splitlines() if x.startswith(f"| {name} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert float(cells[1]) / float(cells[2]) == pytest.approx(s["t"], rel=0.006)
        assert cells[4] == e["covariance"]


# --- a named term closes a documented share of the gap ----------------------------------


def _regression(scale, n=20000, seed=0):
    rng = np.random.default_rng(seed)
    beta = rng.standard_normal(n)
    alpha = rng.standard_normal(n)
    y = 0.1 + beta + scale * beta * alpha + rng.standard_normal(n)
    return {"beta": beta, "alpha": alpha, "Cl": y}


@pytest.mark.parametrize("scale, named", [(0.08, False), (0.5, True)])
def test_a_term_is_named_only_when_it_closes_the_minimum_share_of_the_gap(scale, named):
    """A product term with |t| far above the threshold on 20000 samples, but (scale 0.08) only
    0.3% of the gap: not named; at scale 0.5 (11%): named."""
    data = _regression(scale)
    model = [term(), term({"beta": 1})]
    props = [Proposal(("beta", "alpha"), 1.0, tuple(candidate_forms("beta", "alpha")))]
    cfg = DiscoverConfig()
    terms, found, rows = select_terms("Cl", model, data, props, (0,), 5.0, cfg, 0.04)
    row = rows[0]
    assert abs(row["t"]) > 5.0  # the test alone would name it
    assert (row["gap_reduction"] >= MIN_GAP_REDUCTION) == named
    assert [f.term for f in found] == ([term({"beta": 1, "alpha": 1})] if named else [])
    assert row["accepted"] == named
    if named:
        fin = found[0].final
        assert fin["t"] == fin["estimate"] / fin["std_error"]
        assert fin["gap_reduction"] >= MIN_GAP_REDUCTION
        assert abs(fin["estimate"] - scale) < 4 * fin["std_error"]


def test_final_statistics_are_the_tests_fit_in_the_final_model():
    data = _regression(0.5)
    terms = [term(), term({"beta": 1}), term({"beta": 1, "alpha": 1})]
    fin = final_statistics("Cl", terms, terms[2:], data, data["Cl"], (0,), DiscoverConfig())[terms[2]]
    from aeroderiv_jax.discover._prewhiten import prewhitened_fit
    from aeroderiv_jax.discover._terms import design_matrix

    ref = prewhitened_fit(design_matrix(terms, data), data["Cl"], (0,))
    assert fin["estimate"] == ref["theta"][2] and fin["std_error"] == ref["std_error"][2]
    assert fin["base"]["Cl_beta"] == ref["theta"][1]
    # dropped from the model, the gap (least squares) grows by the share reported
    A = design_matrix(terms, data)
    r_full = data["Cl"] - A @ np.linalg.lstsq(A, data["Cl"], rcond=None)[0]
    r_drop = data["Cl"] - A[:, :2] @ np.linalg.lstsq(A[:, :2], data["Cl"], rcond=None)[0]
    assert fin["gap_reduction"] == pytest.approx(1 - np.std(r_full) / np.std(r_drop), rel=1e-9)


# --- sentences whose numbers agree --------------------------------------------------------


def test_a_break_that_reverses_the_derivative_says_so():
    s = term_sentence("Cn", term({"beta": 1}, "break", {"beta": math.radians(3)}), -8.095,
                      {"Cn_beta": 4.489})
    assert "from 4.489 to -3.606 per rad beyond the knot: it changes sign" in s
    assert "%" not in s and "falls" not in s and "-8.095" in s


@pytest.mark.parametrize("slope, change", [(-0.1928, 0.6 * 0.1928), (-0.1928, -0.4 * 0.1928),
                                           (0.2572, 0.0823), (0.2572, -0.2), (1e-3, 1e-3),
                                           (-2.0, 2.0)])
def test_break_numbers_agree_with_each_other_and_with_the_estimate(slope, change):
    s = break_change_phrase(slope, change)
    m = re.match(r"from (\S+) to (\S+) per rad beyond the knot: (.*)$", s)
    a, b, tail = float(m[1]), float(m[2]), m[3]
    assert a == float(f"{slope:.4g}") and b == float(f"{slope + change:.4g}")
    assert abs((b - a) - change) <= 1e-3 * max(abs(a), abs(b), abs(change))
    if b == 0 or np.sign(a) != np.sign(b):
        assert tail == "it changes sign"
    else:
        pct = float(tail.split("%")[0])
        assert pct == round(100 * (abs(b) - abs(a)) / abs(a))


@pytest.mark.slow
def test_the_sentence_states_the_reported_estimate(cli_run):
    _, rep, _ = cli_run
    name = _named(rep)
    e = rep["effects"][0]
    assert f"by {e['estimate']:+.4g} per unit {name.rsplit('_', 1)[1]}" in e["sentence"]


# --- channels that barely move are no candidates ------------------------------------------


@pytest.mark.slow
def test_a_channel_at_its_noise_level_is_no_candidate(cli_run, clean_sim):
    r, rep, md = cli_run
    assert "qstar" not in rep["channels"]
    ex = {x["channel"]: x for x in rep["checks"]["excluded"]}
    assert set(ex) == {"qstar"} and ex["qstar"]["ratio"] < MIN_CHANNEL_SNR
    assert all("qstar" not in c["pair"] for c in rep["candidates"])
    assert any(ln.startswith("flight.csv: qstar barely moves") for ln in r.stdout.splitlines())
    assert "qstar barely moves on this flight" in md
    # on the suite's flight every channel moves far above its (zero) noise: nothing excluded
    keep, excluded = screen_channels(clean_sim, ("alpha", "beta", "pstar", "qstar", "rstar",
                                                 "da", "de", "dr"))
    assert excluded == [] and len(keep) == 8


def test_the_channel_criterion_against_its_definition():
    rng = np.random.default_rng(1)
    n = 3000
    t = 0.04 * np.arange(n)
    noise = 1e-3 * rng.standard_normal(n)
    chans = {"alpha": 0.05 + 0.03 * np.sin(0.4 * t) + noise,  # std / noise about 21
             "de": 0.01 + 0.01 * np.sin(0.4 * t) + noise}      # about 7
    f = FlightData(t, chans, (0, 1500))
    keep, ex = screen_channels(f, ("alpha", "de"))
    for c in ("alpha", "de"):
        ratio = np.std(chans[c]) / diff_noise_std(chans[c], (0, 1500))
        assert (c in keep) == (ratio >= MIN_CHANNEL_SNR)
    assert keep == ("alpha",) and [x["channel"] for x in ex] == ["de"]


# --- joins are never discrepancies --------------------------------------------------------


def test_windows_never_span_a_join_and_leave_the_chain_margin_out():
    rng = np.random.default_rng(2)
    n, dt, join = 2000, 0.04, 1000
    t = dt * np.arange(n)  # time runs on across the join, as in fAttasAilRud1.asc
    noise = rng.standard_normal(n)
    e = rng.standard_normal(n)
    e[join - 40:join + 40] += 5.0  # a disagreement on both sides of the join
    w = excess_windows(t, e, (0, join), noise=noise, window=25)
    assert w["windows"]
    tj = t[join]
    assert all(x["t_end"] < tj or x["t_start"] >= tj for x in w["windows"])
    assert any(x["t_end"] == pytest.approx(t[join - 1]) for x in w["windows"])
    # spikes in the first and last samples of each segment (a chain's end formulas)
    e2 = rng.standard_normal(n)
    for a, b in ((0, join), (join, n)):
        e2[a:a + 6] += 12.0
        e2[b - 6:b] += 12.0
    assert excess_windows(t, e2, (0, join), noise=noise, window=25)["windows"]
    w2 = excess_windows(t, e2, (0, join), noise=noise, window=25, edge=16)
    assert w2["windows"] == [] and w2["edge"] == 16


def test_chain_margin_follows_the_stencils():
    assert chain_margin({})[0] == 0
    assert chain_margin({"preprocessing": {"chain": "paper", "smoother": "spencer"}})[0] == 16
    assert chain_margin({"preprocessing": {"chain": "matched", "smoother": "spencer"}})[0] == 16
    assert chain_margin({"preprocessing": {"chain": "paper", "smoother": "savgol",
                                           "savgol_window": 21}})[0] == 20
    assert chain_margin({"preprocessing": {"chain": "matched", "smoother": "savgol",
                                           "savgol_window": 21}})[0] == 18


def test_the_chain_end_samples_are_no_discrepancy(clean_sim):
    """The suite's flight from noisy raw sensors through the paper's chain (segments known):
    the end formulas make the coefficients noisier at each join; with the chain's margin
    (16 samples) no coefficient window starts or ends there, and none spans a join."""
    rng = np.random.default_rng(4)
    raw = dict(clean_sim.channels)
    for c, sd in (("p", 0.002), ("q", 0.002), ("r", 0.002), ("ax_acc", 0.05), ("ay_acc", 0.05),
                  ("az_acc", 0.05)):
        raw[c] = raw[c] + sd * rng.standard_normal(clean_sim.n_samples)
    meta = {k: v for k, v in clean_sim.meta.items() if k != "biases"}
    f = coefficients_from_raw(FlightData(clean_sim.t, raw, clean_sim.segments, meta,
                                         name="chain"), ATTAS, biases=None)
    margin = chain_margin(f.meta)[0]
    assert margin == 16
    outs = ("CY", "Cl", "Cn")
    fit = fit_model(linear_baseline(outs, ("beta", "pstar", "rstar", "da", "dr")), f.channels,
                    outs, f.segments)
    cfg = DiscoverConfig()
    b, r = Baseline(fit, None), Refit(fit, None, [], {}, [])
    starts = list(f.segments)
    ends = [s - 1 for s in starts[1:]] + [f.n_samples - 1]

    def near_join(w):
        i0 = int(np.searchsorted(f.t, w["t_start"] - 1e-9))
        i1 = int(np.searchsorted(f.t, w["t_end"] - 1e-9))
        return any(s <= i0 < s + margin for s in starts) or any(e - margin < i1 <= e for e in ends)

    today = locate_disagreement(f, b, r, cfg, margin=0).windows
    assert any(near_join(w) for w in today)  # what the margin is for
    wins = locate_disagreement(f, b, r, cfg).windows  # the margin from the flight's chain
    assert not any(near_join(w) for w in wins)
    for w in wins:
        assert not any(w["t_start"] < f.t[s] <= w["t_end"] for s in starts[1:])


# --- what cannot be told apart comes first --------------------------------------------


def test_channels_that_vary_together_are_reported_with_what_would_separate_them():
    rng = np.random.default_rng(5)
    n = 2000
    t = 0.04 * np.arange(n)
    alpha = 0.1 + 0.05 * np.sin(0.1 * t)
    f = FlightData(t, {"alpha": alpha, "de": -0.9 * alpha + 0.003 * rng.standard_normal(n),
                       "beta": 0.02 * rng.standard_normal(n)})
    rows = confounded_channels(f, ("alpha", "beta", "de"))
    assert [r["channels"] for r in rows] == [["alpha", "de"]]
    r = rows[0]
    assert abs(r["correlation"]) >= CHANNEL_CORRELATION
    assert "fly elevator inputs" in r["separate_by"] and r["separate_by"] in r["sentence"]


@pytest.mark.slow
def test_the_cli_prints_it_and_report_md_starts_with_it(cli_run):
    r, rep, md = cli_run
    rows = rep["cannot_tell_apart"]
    kinds = {x["kind"] for x in rows}
    assert "channels" in kinds  # alpha and de: the elevator steps hold alpha
    ch = next(x for x in rows if x["kind"] == "channels")
    assert set(ch["what"]) == {"alpha", "de"}
    out = r.stdout.splitlines()
    named_at = next(i for i, ln in enumerate(out) if ln.startswith("flight.csv: named"))
    assert any("cannot tell apart" in ln and "alpha" in ln and "de" in ln
               for ln in out[:named_at])
    sections = [ln for ln in md.splitlines() if ln.startswith("## ")]
    assert sections[0] == "## What this flight cannot tell apart"
    top = md.split("## ")[1]
    for x in rows:
        assert x["sentence"] in top and x["separate_by"] in x["sentence"]
    for x in (x for x in rows if x["kind"] == "alias"):
        assert any("cannot tell apart" in ln and x["what"][1] in ln for ln in out[named_at:])


# --- everything checked before any work; no theta ---------------------------------------


@pytest.mark.slow
def test_without_theta_the_simulation_is_skipped_with_one_line_first(cli_run):
    r, rep, md = cli_run
    out = r.stdout.splitlines()
    assert "theta" in out[0] and "not simulated" in out[0]
    assert sum("not simulated" in ln for ln in out) == 1
    # the coefficient part went on
    assert set(rep["gap"]) == {"CY", "Cl", "Cn"}
    assert rep["gap"]["Cl"]["after"] < rep["gap"]["Cl"]["before"]
    assert rep["checks"]["simulate"] is False and "theta" in rep["checks"]["simulation_note"]
    assert "theta" in md.split("## Effects named")[0]


@pytest.fixture(scope="module")
def clean_csv(clean_sim, tmp_path_factory):
    return write_csv(tmp_path_factory.mktemp("checks") / "flight.csv",
                     dataclasses.replace(clean_sim, name="f"), sidecar=True)


@pytest.mark.parametrize("extra, match", [
    (("--arch", "joint:4,4"), "--arch"),
    (("--arch", "per_output:1,6"), "--arch"),
    (("--t-min", "-1"), "--t-min"),
    (("--alpha", "1.5"), "--alpha"),
    (("--iterations", "0"), "iterations"),
    (("--terms", "nope.json"), "nope.json"),
    (("--aircraft", "nope.json"), "nope.json"),
    (("--outputs", "Cl,Cq"), "Cq"),
])
def test_every_option_file_and_channel_is_checked_before_any_work(clean_csv, tmp_path,
                                                                  monkeypatch, extra, match):
    import aeroderiv_jax.discover._network as net

    def trained(*a, **k):
        raise AssertionError("the network was trained before the check")

    monkeypatch.setattr(net, "flexible_fit", trained)
    csv = clean_csv
    out = tmp_path / "out"
    r = run_cli("discover", csv, "-o", out, *extra, cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert match in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()
