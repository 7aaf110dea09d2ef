"""The EEM says when a flight cannot identify a derivative: a regressor that barely varies, a bound
large against the estimate, two regressors that move together."""

import json

import numpy as np
import pytest

from aeroderiv_jax import ATTAS, AeroderivError
from aeroderiv_jax._keys import derivative_key
from aeroderiv_jax.cli import main
from aeroderiv_jax.eem import (
    CORRELATION_MAX,
    EXCITATION_MIN,
    EXCITATION_REFERENCE,
    RSTD_MAX_PCT,
    eem,
    eem_longitudinal,
    eem_table,
)

REGS = ("beta", "pstar", "rstar", "da", "dr")
OUTS = ("CY", "Cl", "Cn")
N = 1500
# excitation of each regressor against its reference: pstar barely varies, dr half as much
RATIO = {"beta": 1.0, "pstar": 0.1, "rstar": 1.0, "da": 1.0, "dr": 0.5}
R_PAIR = 0.95  # rstar and da correlated
# RSTD (%) wanted for a few parameters; every other one gets 5 %
RSTD = {("CY", "dr"): 80.0, ("Cl", "0"): 60.0, ("Cl", "dr"): 45.0}


@pytest.fixture(scope="module")
def constructed():
    """Regressors with exact standard deviations and one exact correlation; a residual exactly
    orthogonal to the regressors, so the estimates are the chosen values and every RSTD is known
    in closed form: RSTD_j = 100 sqrt(s^2 [(A^T A)^-1]_jj) / |theta_j|."""
    rng = np.random.default_rng(7)
    G = rng.standard_normal((N, 5))
    U, _ = np.linalg.qr(G - G.mean(0))  # orthonormal, zero-mean columns
    U *= np.sqrt(N)  # unit population std
    std = {c: RATIO[c] * EXCITATION_REFERENCE[c] for c in REGS}
    X = {
        "beta": 0.01 + std["beta"] * U[:, 0],
        "pstar": std["pstar"] * U[:, 1],
        "rstar": std["rstar"] * U[:, 2],
        "da": std["da"] * (R_PAIR * U[:, 2] + np.sqrt(1 - R_PAIR**2) * U[:, 3]),
        "dr": std["dr"] * U[:, 4],
    }
    A = np.column_stack([np.ones(N)] + [X[c] for c in REGS])
    inv = np.linalg.inv(A.T @ A)
    sigma2 = 1e-6
    e = rng.standard_normal(N)
    e -= A @ np.linalg.lstsq(A, e, rcond=None)[0]
    e *= np.sqrt(sigma2 * (N - A.shape[1])) / np.linalg.norm(e)
    params = ("0",) + REGS
    se = np.sqrt(sigma2 * np.diag(inv))
    theta = {(o, p): 100 * se[j] / RSTD.get((o, p), 5.0) for o in OUTS for j, p in enumerate(params)}
    data = dict(X)
    for o in OUTS:
        data[o] = A @ np.array([theta[o, p] for p in params]) + e
    return data, theta


def expected_flags():
    flags = {}
    for o in OUTS:
        for p in ("0",) + REGS:
            f = []
            if p != "0" and RATIO[p] < EXCITATION_MIN:
                f.append("excitation")
            if p in ("rstar", "da"):
                f.append("correlation")
            if RSTD.get((o, p), 5.0) > RSTD_MAX_PCT:
                f.append("rstd")
            flags[derivative_key(o, p)] = f
    return flags


def test_constructed_case_flags_exactly_what_it_was_built_with(constructed):
    data, theta = constructed
    res = eem(data, OUTS, REGS)
    tab = eem_table(res)
    for (o, p), v in theta.items():  # the residual is orthogonal: the estimates are exact
        assert res.estimate(o, p) == pytest.approx(v, rel=1e-9, abs=1e-12)
    want = expected_flags()
    got = {k: v["flags"] for k, v in tab["EEM"].items()}
    assert got == want
    assert tab["EEM"]["CY_dr"]["rstd_pct"] == pytest.approx(80.0, rel=1e-9)
    assert tab["EEM"]["Cl_dr"]["rstd_pct"] == pytest.approx(45.0, rel=1e-9)  # below 50 %: not flagged
    # the measures, against their definitions in NumPy
    np.testing.assert_allclose(res.excitation, [RATIO[c] for c in REGS], rtol=1e-12)
    np.testing.assert_allclose(res.regressor_std, [np.std(data[c]) for c in REGS], rtol=1e-12)
    ((a, b, r),) = res.correlated_pairs
    assert (a, b) == ("rstar", "da") and r == pytest.approx(R_PAIR, rel=1e-12)
    ident = tab["identifiability"]
    assert ident["correlated_pairs"] == [{"pair": ["rstar", "da"], "r": r}]
    assert ident["regressors"]["pstar"]["excitation"] == pytest.approx(0.1, rel=1e-12)
    assert ident["criteria"] == {
        "excitation_min": EXCITATION_MIN, "excitation": ident["criteria"]["excitation"],
        "rstd_max_pct": RSTD_MAX_PCT, "correlation_max": CORRELATION_MAX,
    }
    assert set(ident["flagged"]) == {k for k, v in want.items() if v}
    assert "pstar barely varies" in ident["flagged"]["CY_p"][0]
    json.dumps(tab)  # the table is plain JSON


def test_excitation_reference_options(constructed):
    data, _ = constructed
    off = eem(data, OUTS, REGS, excitation_reference=None)
    assert not any("excitation" in c for m in off.flags.values() for c, _ in m)
    assert np.all(np.isnan(off.excitation))
    own = eem(data, OUTS, REGS, excitation_reference={"beta": 1.0})  # beta varies little against 1 rad
    assert [c for c, _ in own.flags["CY_beta"]] == ["excitation"]
    assert "CY_p" not in own.flags  # pstar has no reference there
    with pytest.raises(AeroderivError, match="excitation_reference\\['beta'\\]"):
        eem(data, OUTS, REGS, excitation_reference={"beta": -1.0})


def test_cli_prints_and_writes_the_flags(constructed, tmp_path, capsys):
    data, _ = constructed
    csv = tmp_path / "built.csv"
    names = ["t", *REGS, *OUTS]
    cols = [0.04 * np.arange(N)] + [data[c] for c in REGS + OUTS]
    csv.write_text(",".join(names) + "\n" + "\n".join(",".join(repr(float(v)) for v in row)
                                                       for row in np.column_stack(cols)) + "\n")
    js = tmp_path / "eem.json"
    assert main(["eem", str(csv), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    row = next(ln for ln in text.splitlines() if ln.startswith("CY_p "))
    assert row.split()[-1] == "E"
    row = next(ln for ln in text.splitlines() if ln.startswith("CY_dr "))
    assert row.split()[-1] == "R"
    row = next(ln for ln in text.splitlines() if ln.startswith("CY_da "))
    assert row.split()[-1] == "C"
    assert "not identifiable on this flight" in text and "rstar and da correlated" in text
    doc = json.loads(js.read_text())
    assert {k: v["flags"] for k, v in doc["EEM"].items()} == expected_flags()
    assert doc["identifiability"]["correlated_pairs"][0]["pair"] == ["rstar", "da"]


# ---------------------------------------------------------------- the real records
def test_excitation_reference_is_the_papers_records(attas_path):
    from aeroderiv_jax.flight import load_paper_flight

    f = load_paper_flight(attas_path)
    for c, ref in EXCITATION_REFERENCE.items():
        assert np.std(f[c]) == pytest.approx(ref, rel=5e-3), c  # written to three digits
    tab = eem_table([eem(f)] + eem_longitudinal(f))
    assert all(not v["flags"] for v in tab["EEM"].values())  # the paper's flight identifies all


@pytest.mark.slow
def test_elevator_flight_cannot_identify_the_lateral_derivatives(attas_path):
    from aeroderiv_jax.flight import coefficients_from_raw, read_attas

    f = coefficients_from_raw(read_attas(attas_path / "fAttasElv1.mat"), ATTAS)
    res = eem(f)
    tab = eem_table(res)["EEM"]
    # the lateral regressors move at most a fifth as much as on the lateral manoeuvres
    assert np.all(res.excitation < 0.25)
    assert "excitation" in tab["Cl_dr"]["flags"]
    for k, v in tab.items():
        if not k.endswith("_0"):
            assert "excitation" in v["flags"], k
    # while its longitudinal derivatives are identified
    assert all(not v["flags"] for v in eem_table(eem_longitudinal(f))["EEM"].values())


@pytest.mark.slow
def test_aileron_rudder_flight_cannot_identify_the_pitch_damping(attas_path):
    from aeroderiv_jax.flight import coefficients_from_raw, read_attas

    f = coefficients_from_raw(read_attas(attas_path / "fAttasAilRud1.asc", segments=[752]), ATTAS)
    lift, pitch = eem_longitudinal(f)
    tab = eem_table([lift, pitch])["EEM"]
    assert tab["Cm_q"]["avg"] > 0  # the wrong sign, and flagged
    assert "excitation" in tab["Cm_q"]["flags"]
    assert all("excitation" in tab[k]["flags"] for k in ("Cm_alpha", "Cm_de", "CL_alpha"))
    assert all(not v["flags"] for v in eem_table(eem(f))["EEM"].values())  # lateral: identified
