"""The coloured-residual estimators (aeroderiv_jax._colored) against plain-NumPy double loops of
their formulas, the OEM's own transcription of the same double sum, their names and defaults
(library and ``aeroderiv eem --colored``), and the regressor origin of the EEM."""

import json

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax._colored import colored_middle, colored_middle_segments, resolve_colored
from aeroderiv_jax.cli import main
from aeroderiv_jax.eem import eem
from aeroderiv_jax.flight import FlightData, smoothed_first_value, write_csv

EPS = np.finfo(float).eps


def _autocorr(v, lag):
    """Biased R_vv(lag) = (1/N) sum_k v_k v_(k+lag)^T, v (N, ny), any sign of lag."""
    N = v.shape[0]
    if lag >= 0:
        return v[: N - lag].T @ v[lag:] / N
    return (v[: N + lag].T @ v[-lag:] / N).T


def _middle_loops(v, T, weight):
    """sum_i sum_j T_i^T w(|i - j|) R_vv(i - j) T_j, element by element (v (N, ny), T (N, ny, p))."""
    N = v.shape[0]
    M = np.zeros((T.shape[2], T.shape[2]))
    for i in range(N):
        for j in range(N):
            M += weight(abs(i - j)) * T[i].T @ _autocorr(v, i - j) @ T[j]
    return M


def _scalar_loops(x, r, weight):
    """The EEM's middle matrix sum_i sum_j x_i r_ij x_j' with r_ij = w |i-j| (1/N) sum_k r_k r_k+|i-j|."""
    N, p = x.shape
    # sum_k r_k r_k+|i-j| depends on |i-j| only: the same scalar loop, once per lag, not per (i, j)
    lagsum = [sum(r[m] * r[m + k] for m in range(N - k)) for k in range(N)]
    M = np.zeros((p, p))
    for i in range(N):
        for j in range(N):
            k = abs(i - j)
            rij = weight(k) * lagsum[k] / N
            M += rij * np.outer(x[i], x[j])
    return M


def _bartlett(L):
    return lambda k: max(0.0, 1.0 - k / (L + 1))


def _problem(seed=0, n=41, p=3, ny=1):
    rng = np.random.default_rng(seed)
    x = np.column_stack([np.ones(n), rng.normal(size=(n, p - 1))])
    e = rng.normal(size=(n + 5, ny))
    v = np.cumsum(e, axis=0)[5:] * 0.3 + e[5:]  # strongly coloured
    return x, v


@pytest.mark.slow
@pytest.mark.parametrize("method, max_lag", [("morelli", None), ("newey-west", 4), ("newey-west", 0)])
def test_scalar_middle_matches_the_formula_loop(method, max_lag):
    x, v = _problem()
    w = (lambda k: 1.0) if method == "morelli" else _bartlett(max_lag)
    ref = _scalar_loops(x, v[:, 0], w)
    got = np.asarray(colored_middle(v[:, 0], x, method=method, max_lag=max_lag))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e3 * EPS * np.abs(ref).max())


@pytest.mark.slow
@pytest.mark.parametrize("method, max_lag", [("morelli", None), ("newey-west", 3)])
def test_matrix_middle_matches_the_loop_and_the_oem_transcription(method, max_lag):
    """Several outputs with cross-correlation and a weighting R^-1: the OEM's form."""
    from aeroderiv_jax.oem._crb import colored_middle_direct

    rng = np.random.default_rng(1)
    N, ny, p = 29, 2, 3
    v = np.cumsum(rng.normal(size=(N, ny)), axis=0) @ np.array([[1.0, 0.4], [0.0, 0.7]])
    S = rng.normal(size=(N, ny, p))
    Rinv = np.linalg.inv(np.array([[2.0, 0.3], [0.3, 0.5]]))
    T = np.einsum("ab,kbp->kap", Rinv, S)
    w = (lambda k: 1.0) if method == "morelli" else _bartlett(max_lag)
    ref = _middle_loops(v, T, w)
    got = np.asarray(colored_middle(v, S, Rinv, method=method, max_lag=max_lag))
    tol = 1e3 * EPS * np.abs(ref).max()
    np.testing.assert_allclose(got, 0.5 * (ref + ref.T), rtol=0, atol=tol)
    got_np = colored_middle(v, S, Rinv, method=method, max_lag=max_lag, xp=np)  # the OEM's NumPy path
    assert isinstance(got_np, np.ndarray) and got_np.dtype == np.float64
    np.testing.assert_allclose(got_np, 0.5 * (ref + ref.T), rtol=0, atol=tol)
    if method == "morelli":  # the OEM's own double loop is the same formula
        np.testing.assert_allclose(got, colored_middle_direct(v, S, Rinv), rtol=0, atol=tol)


@pytest.mark.slow
def test_segments_never_pair_across_a_boundary():
    x, v = _problem(n=30)
    got = np.asarray(colored_middle_segments(v, x[:, None, :], (12,), method="morelli"))
    ref = _middle_loops(v[:12], x[:12, None, :], lambda k: 1.0) + _middle_loops(v[12:], x[12:, None, :], lambda k: 1.0)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e3 * EPS * np.abs(ref).max())
    got_np = colored_middle_segments(v, x[:, None, :], (12,), method="morelli", xp=np)
    np.testing.assert_allclose(got_np, ref, rtol=0, atol=1e3 * EPS * np.abs(ref).max())


@pytest.mark.slow
def test_newey_west_with_a_lag_past_the_record_is_the_bartlett_sum_of_every_lag():
    x, v = _problem(n=20)
    got = np.asarray(colored_middle(v, x, method="newey-west", max_lag=100))
    ref = _scalar_loops(x, v[:, 0], _bartlett(100))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e3 * EPS * np.abs(ref).max())
    assert not np.allclose(got, np.asarray(colored_middle(v, x, method="morelli")))


def test_names_and_the_meaning_of_colored_true():
    assert resolve_colored(False) == (None, None)
    assert resolve_colored(True) == ("morelli", None)
    assert resolve_colored(True, 7) == ("newey-west", 7)
    assert resolve_colored("morelli") == ("morelli", None)
    assert resolve_colored("newey-west", 5) == ("newey-west", 5)
    for bad, lag, word in [("newey-west", None, "needs max_lag"), ("morelli", 3, "every lag"),
                           ("hac", None, "unknown estimator"), (False, 3, "ask for colored"),
                           (True, -1, "non-negative"), (True, 2.5, "non-negative")]:
        with pytest.raises(AeroderivError, match=word):
            resolve_colored(bad, lag)


def _flight(n=300, seed=3):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.05
    x1 = np.sin(0.9 * t) + 0.1 * rng.normal(size=n)
    x2 = np.sign(np.sin(0.4 * t)) + 0.1 * rng.normal(size=n)
    e = np.convolve(rng.normal(size=n + 20), np.ones(8) / 8, "same")[10:-10]
    z = 0.3 + 1.5 * x1 - 0.7 * x2 + 0.05 * e
    return FlightData(t, {"x1": x1, "x2": x2, "CZ": z}, (0,), {}, name="synthetic")


@pytest.mark.slow
def test_eem_estimators_by_name_and_by_the_old_flag():
    f = _flight()
    a = eem(f, ("CZ",), ("x1", "x2"), colored="morelli", excitation_reference=None)
    b = eem(f, ("CZ",), ("x1", "x2"), colored=True, excitation_reference=None)
    np.testing.assert_array_equal(a.std_error, b.std_error)
    assert a.colored_method == b.colored_method == "morelli" and a.colored
    c = eem(f, ("CZ",), ("x1", "x2"), colored="newey-west", max_lag=6, excitation_reference=None)
    d = eem(f, ("CZ",), ("x1", "x2"), colored=True, max_lag=6, excitation_reference=None)
    np.testing.assert_array_equal(c.std_error, d.std_error)
    assert c.colored_method == "newey-west" and c.max_lag == 6
    A = np.column_stack([np.ones(f.n_samples), f["x1"], f["x2"]])
    xtx_inv = np.linalg.inv(A.T @ A)
    for res, w in ((a, lambda k: 1.0), (c, _bartlett(6))):
        ref = xtx_inv @ _scalar_loops(A, np.asarray(res.residuals[:, 0]), w) @ xtx_inv
        np.testing.assert_allclose(res.std_error_colored[0], np.sqrt(np.diag(ref)), rtol=1e6 * EPS)
    with pytest.raises(AeroderivError, match="needs max_lag"):
        eem(f, ("CZ",), ("x1", "x2"), colored="newey-west")
    with pytest.raises(AeroderivError, match="ask for colored"):
        eem(f, ("CZ",), ("x1", "x2"), max_lag=3)


def test_origin_moves_only_the_constant():
    f = _flight()
    x0 = {"x1": 0.2, "x2": -0.4}
    a = eem(f, ("CZ",), ("x1", "x2"), colored="morelli", excitation_reference=None)
    b = eem(f, ("CZ",), ("x1", "x2"), colored="morelli", origin=x0, excitation_reference=None)
    th = np.asarray(a.theta[0])
    np.testing.assert_allclose(b.theta[0, 1:], th[1:], rtol=1e3 * EPS)
    np.testing.assert_allclose(b.theta[0, 0], th[0] + th[1] * 0.2 - th[2] * 0.4, rtol=1e3 * EPS)
    for se in ("std_error_white", "std_error_colored"):
        np.testing.assert_allclose(getattr(b, se)[0, 1:], getattr(a, se)[0, 1:], rtol=1e6 * EPS)
    # the constant's variance: e' Cov e with e = (1, x0), the delta rule of a linear shift
    e = np.array([1.0, 0.2, -0.4])
    for cov_a, se_b in ((a.covariance[0], b.std_error[0, 0]),):
        np.testing.assert_allclose(se_b, np.sqrt(e @ np.asarray(cov_a) @ e), rtol=1e6 * EPS)
    assert dict(b.origin) == x0
    with pytest.raises(AeroderivError, match="not among the regressors"):
        eem(f, ("CZ",), ("x1",), origin={"x2": 1.0})


def test_smoothed_first_value_keeps_a_constant_and_follows_the_signal():
    n, dt = 401, 0.02
    assert smoothed_first_value(np.full(n, 0.37), dt) == pytest.approx(0.37, rel=64 * EPS)
    t = np.arange(n) * dt
    rng = np.random.default_rng(0)
    slow = 0.5 + 0.2 * np.sin(2 * np.pi * 0.1 * t)  # well inside the 1 Hz band
    noisy = slow + 0.05 * rng.normal(size=n)
    got = smoothed_first_value(noisy, dt, 1.0)
    assert abs(got - slow[0]) < abs(noisy[0] - slow[0]) or abs(got - slow[0]) < 0.02
    both = smoothed_first_value(np.column_stack([noisy, 2 * noisy]), dt, 1.0)
    np.testing.assert_allclose(both, [got, 2 * got], rtol=1e3 * EPS)


# --- the command line ------------------------------------------------------------------------------

@pytest.fixture
def flight_csv(tmp_path):
    out = tmp_path / "f.csv"
    write_csv(out, _flight())
    return out


def _run(capsys, *argv):
    rc = main(["eem", *map(str, argv)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.slow
def test_cli_colored_spellings(flight_csv, tmp_path, capsys):
    base = ["--outputs", "CZ", "--inputs", "x1,x2"]
    docs = {}
    for name, extra in [("white", []), ("bare", ["--colored"]), ("morelli", ["--colored", "morelli"]),
                        ("nw", ["--colored", "newey-west", "--max-lag", "6"]),
                        ("bare_lag", ["--colored", "--max-lag", "6"])]:
        j = tmp_path / f"{name}.json"
        rc, out, err = _run(capsys, flight_csv, *base, *extra, "--json", j)
        assert rc == 0, err
        docs[name] = json.loads(j.read_text())
    # the old order: the flag right before the file
    j = tmp_path / "old.json"
    rc, out, err = _run(capsys, *base, "--colored", flight_csv, "--json", j)
    assert rc == 0, err
    docs["old"] = json.loads(j.read_text())
    assert docs["bare"]["colored"] == docs["morelli"]["colored"] == docs["old"]["colored"] == "morelli"
    assert docs["nw"]["colored"] == docs["bare_lag"]["colored"] == "newey-west"
    assert docs["white"]["colored"] is None and docs["white"]["bound"] == "white"
    for k in docs["white"]["EEM"]:
        w = docs["white"]["EEM"][k]
        assert w["std"] == w["std_white"]
        for name in ("bare", "morelli", "old"):
            assert docs[name]["EEM"][k]["std"] == docs["morelli"]["EEM"][k]["std"]
            assert docs[name]["EEM"][k]["std_white"] == w["std"]
        assert docs["nw"]["EEM"][k]["std"] == docs["bare_lag"]["EEM"][k]["std"]
        assert docs["nw"]["EEM"][k]["std"] != docs["morelli"]["EEM"][k]["std"]
    ref = eem(_flight(), ("CZ",), ("x1", "x2"), colored="morelli")
    assert docs["morelli"]["EEM"]["CZ_0"]["std"] == pytest.approx(float(ref.std_error[0, 0]), rel=1e3 * EPS)


@pytest.mark.parametrize("argv, word", [
    (["--colored", "newey-west"], "needs --max-lag"),
    (["--colored", "morelli", "--max-lag", "3"], "is for --colored newey-west"),
    (["--colored", "hac"], "unknown estimator 'hac'"),
    (["--max-lag", "3"], "needs --colored"),
    (["--outputs", "CZ"], "go together"),
    (["--outputs", "CZ", "--inputs", "x1,nope"], "no input channel 'nope'"),
    (["--outputs", "Cm", "--inputs", "x1"], "no output channel 'Cm'"),
])
def test_cli_bad_options_one_line_exit_2(flight_csv, capsys, argv, word):
    rc, out, err = _run(capsys, flight_csv, *argv)
    assert rc == 2
    assert word in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_cli_json_never_overwrites_the_input(flight_csv, tmp_path, capsys):
    from aeroderiv_jax.flight import sidecar_path, write_sidecar

    write_sidecar(flight_csv, _flight())
    side = sidecar_path(flight_csv)
    before = side.read_text()
    rc, out, err = _run(capsys, flight_csv, "--outputs", "CZ", "--inputs", "x1", "--json", side, "--force")
    assert rc == 2 and "would overwrite the input" in err and side.read_text() == before
    j = tmp_path / "e.json"
    j.write_text("{}")
    rc, out, err = _run(capsys, flight_csv, "--outputs", "CZ", "--inputs", "x1", "--json", j)
    assert rc == 2 and "exists (use --force" in err and j.read_text() == "{}"
    rc, out, err = _run(capsys, flight_csv, "--outputs", "CZ", "--inputs", "x1", "--json", j, "--force")
    assert rc == 0 and "EEM" in json.loads(j.read_text())
