"""Equation-error method against independent references: numpy.linalg.lstsq with textbook
formulas, a noise-free known truth, a double-loop transcription of the coloured-residual bound,
the exact covariance of AR(1) residuals, and the paper's Table 2 EEM column on the real records."""

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax._keys import lateral_keys
from aeroderiv_jax.eem import eem, eem_longitudinal, eem_table
from aeroderiv_jax.flight import FlightData

EPS = np.finfo(float).eps
REGS = ("beta", "pstar", "rstar", "da", "dr")


def _synthetic(n=400, seed=0, noise=0.01):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.04
    X = np.stack(
        [0.05 * np.sin(0.7 * t), 0.02 * np.sin(1.3 * t + 1), 0.01 * np.cos(0.9 * t), 0.03 * np.sign(np.sin(0.5 * t)),
         0.02 * np.sin(2.1 * t)], 1
    ) + 0.002 * rng.normal(size=(n, 5))
    theta = np.array([[-0.007, -1.05, 0.2, 0.6, 0.01, 0.19], [-0.0003, -0.11, -0.75, 0.29, -0.19, 0.04],
                      [0.003, 0.26, -0.09, -0.13, -0.012, -0.14]])
    A = np.column_stack([np.ones(n), X])
    Z = A @ theta.T + noise * rng.normal(size=(n, 3)) * [1, 0.1, 0.1]
    return t, X, Z, theta


def _ols_reference(X, z):
    A = np.column_stack([np.ones(len(z)), X])
    th, *_ = np.linalg.lstsq(A, z, rcond=None)
    v = z - A @ th
    s2 = v @ v / (len(z) - A.shape[1])
    se = np.sqrt(s2 * np.diag(np.linalg.inv(A.T @ A)))
    r2 = 1 - v @ v / np.sum((z - z.mean()) ** 2)
    return th, se, r2, v


def _cond(X):
    return np.linalg.cond(np.column_stack([np.ones(len(X)), X]))


def test_matches_lstsq_and_textbook_formulas():
    t, X, Z, _ = _synthetic()
    res = eem((X, Z), ("CY", "Cl", "Cn"), REGS)
    tol = 64 * EPS * _cond(X) ** 2  # normal-equation level for the standard errors
    for i in range(3):
        th, se, r2, v = _ols_reference(X, Z[:, i])
        np.testing.assert_allclose(res.theta[i], th, rtol=64 * EPS * _cond(X), atol=64 * EPS * _cond(X) * np.abs(th).max())
        np.testing.assert_allclose(res.std_error[i], se, rtol=tol)
        np.testing.assert_allclose(res.rstd_pct[i], 100 * se / np.abs(th), rtol=tol + 64 * EPS * _cond(X) ** 2)
        assert abs(float(res.r2[i]) - r2) <= tol
        np.testing.assert_allclose(res.residuals[:, i], v, rtol=0, atol=64 * EPS * _cond(X) * np.abs(Z[:, i]).max())
    np.testing.assert_allclose(res.correlation, np.corrcoef(X, rowvar=False), rtol=0, atol=64 * EPS)
    np.testing.assert_allclose(res.fitted + res.residuals, Z, rtol=0, atol=64 * EPS * np.abs(Z).max())


def test_noise_free_known_truth():
    t, X, _, theta = _synthetic()
    Z = np.column_stack([np.ones(len(t)), X]) @ theta.T
    res = eem({**dict(zip(REGS, X.T)), "CY": Z[:, 0], "Cl": Z[:, 1], "Cn": Z[:, 2]})
    np.testing.assert_allclose(res.theta, theta, rtol=0, atol=64 * EPS * _cond(X) * np.abs(Z).max())
    assert res.params == ("0", *REGS) and res.regressors == REGS
    assert res.estimate("Cl", "p") == float(res.theta[1, 2]) == res.estimate("Cl", "pstar")


def _colored_loops(A, v, segments, max_lag):
    """Morelli & Klein: (A'A)^-1 [sum_i sum_j a_i R(i-j) a_j'] (A'A)^-1, per segment, loops;
    with max_lag L, lag k weighted by Bartlett's 1 - k/(L+1) (Newey-West)."""
    n, p = A.shape
    mid = np.zeros((p, p))
    bounds = list(segments) + [n]
    for a, b in zip(bounds[:-1], bounds[1:]):
        m = b - a
        R = np.array([sum(v[a + i] * v[a + i + k] for i in range(m - k)) / m for k in range(m)])
        for i in range(m):
            for j in range(m):
                k = abs(i - j)
                w = 1.0 if max_lag is None else max(0.0, 1.0 - k / (max_lag + 1))
                mid += np.outer(A[a + i], A[a + j]) * R[k] * w
    Ci = np.linalg.inv(A.T @ A)
    return Ci @ mid @ Ci


@pytest.mark.parametrize("max_lag", [None, 4])
@pytest.mark.slow
def test_colored_bound_matches_double_loop(max_lag):
    t, X, Z, _ = _synthetic(n=70, seed=3)
    X = X[:, :2]
    segs = (0, 30)
    f = FlightData(t, {"beta": X[:, 0], "pstar": X[:, 1], "CY": Z[:, 0], "Cn": Z[:, 2]}, segs)
    res = eem(f, ("CY", "Cn"), ("beta", "pstar"), colored=True, max_lag=max_lag)
    A = np.column_stack([np.ones(70), X])
    for i in range(2):
        ref = _colored_loops(A, np.asarray(res.residuals[:, i]), segs, max_lag)
        np.testing.assert_allclose(res.covariance[i], ref, rtol=1e3 * EPS * _cond(X) ** 2,
                                   atol=1e3 * EPS * _cond(X) ** 2 * np.abs(ref).max())
        np.testing.assert_allclose(res.std_error_colored[i], np.sqrt(np.diag(ref)), rtol=1e3 * EPS * _cond(X) ** 2)
    white = eem(f, ("CY", "Cn"), ("beta", "pstar"))
    # the same formula, but colored=True compiles another XLA program (the coloured terms beside
    # it): each within the normal-equation level 64 eps cond^2 of exact (as above)
    np.testing.assert_allclose(white.std_error, res.std_error_white, rtol=2 * 64 * EPS * _cond(X) ** 2)
    assert white.std_error_colored is None


@pytest.mark.parametrize("max_lag", [None, 30])
@pytest.mark.slow
def test_colored_bound_on_ar1_residuals(max_lag):
    """AR(1) noise, rho = 0.8, covariance S_ij = s^2 rho^|i-j| / (1 - rho^2). The true
    parameter covariance is (A'A)^-1 A' S A (A'A)^-1; the white bound misses it by about
    (1 + rho) / (1 - rho) = 9 in variance. The coloured estimate is linear in the residual
    products, so its expectation is exact: E[v v'] = M S M with M = I - A (A'A)^-1 A'. The
    Monte Carlo mean must meet that expectation within its statistical error, and lie far closer
    to the truth than the white bound does (the truncated one; the all-lag sum is biased low
    for the constant, see eem's docstring)."""
    n, rho, s, reps = 500, 0.8, 0.01, 100
    t = np.arange(n) * 0.04
    x = np.sin(0.9 * t) + 0.3 * np.sin(2.3 * t)
    A = np.column_stack([np.ones(n), x])
    k = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    Sig = s**2 * rho**k / (1 - rho**2)
    Ci = np.linalg.inv(A.T @ A)
    truth = np.diag(Ci @ A.T @ Sig @ A @ Ci)
    M = np.eye(n) - A @ Ci @ A.T
    Evv = M @ Sig @ M
    ER = np.array([np.trace(Evv, offset=j) / n for j in range(n)])
    w = np.ones(n) if max_lag is None else np.clip(1 - np.arange(n) / (max_lag + 1), 0, None)
    expected = np.diag(Ci @ A.T @ (ER * w)[k] @ A @ Ci)
    rng = np.random.default_rng(7)
    chol = np.linalg.cholesky(Sig)
    col, wht = [], []
    for _ in range(reps):
        z = 0.1 + 0.5 * x + chol @ rng.normal(size=n)
        r = eem({"x": x, "CY": z}, ("CY",), ("x",), colored=True, max_lag=max_lag)
        col.append(np.asarray(r.std_error_colored[0]) ** 2)
        wht.append(np.asarray(r.std_error_white[0]) ** 2)
    col, wht = np.array(col), np.array(wht)
    se_mean = col.std(axis=0, ddof=1) / np.sqrt(reps)
    assert np.all(np.abs(col.mean(0) - expected) <= 4 * se_mean)
    assert np.all(wht.mean(0) < truth / 4)
    white = np.diag(Ci) * s**2 / (1 - rho**2)  # E of the white bound, up to O(p/N)
    if max_lag is not None:  # the truncated, weighted sum is the one that comes near the truth
        assert np.all(np.abs(expected - truth) < np.abs(white - truth) / 2)


def test_rstd_uses_absolute_value_and_table_keys():
    t, X, Z, _ = _synthetic()
    f = FlightData(t, {**dict(zip(REGS, X.T)), "CY": Z[:, 0], "Cl": Z[:, 1], "Cn": Z[:, 2]})
    res = eem(f)
    assert np.all(np.asarray(res.rstd_pct) > 0)
    tab = eem_table(res)
    assert list(tab["EEM"]) == lateral_keys()
    assert set(tab["R2"]) == {"CY", "Cl", "Cn"}
    assert tab["EEM"]["Cl_p"]["avg"] == res.estimate("Cl", "p")
    assert tab["EEM"]["Cl_p"]["rstd_pct"] == pytest.approx(100 * tab["EEM"]["Cl_p"]["std"] / abs(tab["EEM"]["Cl_p"]["avg"]), rel=4 * EPS)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda c: c.update(da=np.full_like(c["da"], 0.01)), "regressor 'da' has no variance"),
        (lambda c: c["beta"].__setitem__(7, np.nan), "channel 'beta' is not finite at sample 7"),
        (lambda c: c.update(dr=c["dr"][:-1]), "channel 'dr' has 399 samples"),
        (lambda c: c.pop("rstar"), "no regressor channel 'rstar'"),
        (lambda c: c.update(dr=2 * c["beta"]), "'beta' and 'dr' are collinear"),
        (lambda c: c.update(CY=np.zeros_like(c["CY"])), "output 'CY' has no variance"),
    ],
)
def test_bad_input(mutate, match):
    t, X, Z, _ = _synthetic()
    ch = {**{k: v.copy() for k, v in zip(REGS, X.T)}, "CY": Z[:, 0], "Cl": Z[:, 1], "Cn": Z[:, 2]}
    mutate(ch)
    with pytest.raises(AeroderivError, match=match):
        eem(ch)
    with pytest.raises(AeroderivError, match="cannot determine"):
        eem({k: v[:5] for k, v in zip(REGS, X.T)} | {"CY": Z[:5, 0], "Cl": Z[:5, 1], "Cn": Z[:5, 2]})


# The paper's Table 2, EEM column: estimate, RSTD %.
TABLE2_EEM = {
    "CY_0": (-0.0071, 0.70), "CY_beta": (-1.0483, 0.20), "CY_p": (0.2058, 2.81), "CY_r": (0.6157, 2.57),
    "CY_da": (0.0083, 12.93), "CY_dr": (0.1909, 1.79),
    "Cl_0": (-0.0002, 7.18), "Cl_beta": (-0.1127, 0.74), "Cl_p": (-0.7557, 0.30), "Cl_r": (0.2866, 2.18),
    "Cl_da": (-0.1928, 0.22), "Cl_dr": (0.0439, 3.06),
    "Cn_0": (0.0029, 0.71), "Cn_beta": (0.2572, 0.34), "Cn_p": (-0.0921, 2.57), "Cn_r": (-0.1265, 5.13),
    "Cn_da": (-0.0119, 3.74), "Cn_dr": (-0.1430, 0.98),
}
# Where a faithful chain cannot meet the printed value, the independent transcription's value
# (PAPER-NOTES.md: CY_r 0.6160; Cl_0 -0.000315 with RSTD 6.21 %) is the reference.
INDEPENDENT = {"CY_r": (0.6160, 2.57), "Cl_0": (-0.0003, 6.21)}


def test_table2_eem_column(attas_path):
    from aeroderiv_jax.flight import load_paper_flight

    f = load_paper_flight(attas_path)
    assert f.n_samples == 2128 and f.segments == (0, 626, 1377)
    tab = eem_table(eem(f))["EEM"]
    unit, rstd_tol = 1e-4, 0.1  # one unit of the 4th decimal; 0.1 percentage point
    for key, (avg, rstd) in TABLE2_EEM.items():
        ref_avg, ref_rstd = INDEPENDENT.get(key, (avg, rstd))
        ours = tab[key]
        # the printed value is ours rounded to 4 decimals, give or take one unit
        assert abs(round(ours["avg"], 4) - ref_avg) <= unit * (1 + 1e-9), (key, ours["avg"], ref_avg)
        assert abs(ours["rstd_pct"] - ref_rstd) <= rstd_tol, (key, ours["rstd_pct"], ref_rstd)
    # the two that differ from print, as the independent transcription found them
    assert round(tab["CY_r"]["avg"], 4) == 0.6160 and abs(tab["Cl_0"]["avg"] + 0.000315) < 5e-6


def test_longitudinal_sanity(attas_path):
    """CD, CL on (1, alpha); Cm on (1, alpha, q*, de), against lstsq and physics: a lift slope
    between a finite wing's (Helmbold, aspect ratio b^2/S) minus margin and 2 pi; a statically
    stable, pitch-damped aircraft with a nose-down elevator (Cm_alpha, Cm_q, Cm_de < 0)."""
    from aeroderiv_jax.flight import load_paper_flight

    f = load_paper_flight(attas_path)
    lift, pitch = eem_longitudinal(f)
    th, se, r2, _ = _ols_reference(f.matrix(["alpha", "qstar", "de"]), f["Cm"])
    np.testing.assert_allclose(pitch.theta[0], th, rtol=1e-9)
    tab = eem_table([lift, pitch])
    ar = 21.5**2 / 64.0
    helmbold = 2 * np.pi * ar / (2 + np.sqrt(ar**2 + 4))
    assert 0.8 * helmbold < tab["EEM"]["CL_alpha"]["avg"] < 2 * np.pi
    assert tab["EEM"]["Cm_alpha"]["avg"] < 0 and tab["EEM"]["Cm_q"]["avg"] < 0 and tab["EEM"]["Cm_de"]["avg"] < 0
    assert tab["R2"]["CL"] > 0.99
