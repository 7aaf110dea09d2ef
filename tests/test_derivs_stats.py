"""Statistics (Eq. 25), constants, reconstruction, RMS history, results tables and their Markdown,
each against a NumPy transcription written here."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax._keys import lateral_keys
from aeroderiv_jax.derivs import (
    avg_rstd,
    constants,
    default_steps,
    delta_method,
    derivative_keys,
    derivative_history,
    derivative_rms_history,
    method_tables,
    pdm,
    pdm_seeds,
    reconstruct,
    reconstruct_from_table,
    reconstruct_linear,
    results_table,
    seed_stats,
    truth_table,
)
from aeroderiv_jax.nn import Model, fit_scaling, predict_batch
from aeroderiv_jax.report import results_markdown, table2_markdown

EPS = np.finfo(np.float64).eps
INPUTS = ("beta", "pstar", "rstar", "da", "dr")
OUTPUTS = ("CY", "Cl", "Cn")
RTOL = 1e3 * EPS  # sums and means of <= a few hundred terms


def np_eq25(v, axis, ddof=0):
    avg = np.mean(v, axis=axis)
    return avg, 100 * np.std(v, axis=axis, ddof=ddof) / np.abs(avg)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, (50, 5)) * [0.1, 0.05, 0.02, 0.05, 0.05]
    Y = rng.normal(size=(50, 3)) * [0.05, 0.01, 0.01] + [-0.007, 0.0, 0.003]
    return X, Y


def model_for(data, layout="per_output", seeds=None, key=0):
    X, Y = data
    rng = np.random.default_rng(key)
    sizes = (5, 6, 3) if layout == "joint" else (5, 1, 13, 1)
    lead = (() if seeds is None else (seeds,)) + (() if layout == "joint" else (3,))
    params = tuple(jnp.asarray(rng.normal(size=lead + (a + 1, b))) for a, b in zip(sizes[:-1], sizes[1:]))
    return Model(params, fit_scaling(X), fit_scaling(Y), INPUTS, OUTPUTS, 1.0, layout)


@pytest.mark.slow
def test_avg_rstd_is_eq25():
    v = np.random.default_rng(0).normal(1.5, 0.3, (40, 3, 5))
    for axis in (0, (0, 1)):
        for ddof in (0, 1):
            got = avg_rstd(v, axis, ddof=ddof)
            avg, rstd = np_eq25(v, axis, ddof)
            np.testing.assert_allclose(got.avg, avg, rtol=RTOL)
            np.testing.assert_allclose(got.rstd_pct, rstd, rtol=RTOL)
            np.testing.assert_allclose(got.std, np.std(v, axis=axis, ddof=ddof), rtol=RTOL)
    # |AVG|: a negative average gives a positive RSTD; a zero one an infinite RSTD
    assert float(avg_rstd(-v[:, 0, 0]).rstd_pct) > 0
    assert np.isinf(float(avg_rstd(np.array([-1.0, 1.0])).rstd_pct))


def test_seed_stats_over_samples_seeds_both():
    v = np.random.default_rng(1).normal(2.0, 0.5, (4, 30, 3, 5))
    s = seed_stats(v, "samples")
    np.testing.assert_allclose(s.rstd_pct, np_eq25(v, 1)[1], rtol=RTOL)
    s = seed_stats(v, "seeds")
    np.testing.assert_allclose(s.avg, np.mean(v.mean(1), 0), rtol=RTOL)
    np.testing.assert_allclose(s.rstd_pct, np_eq25(v.mean(1), 0)[1], rtol=RTOL)
    s = seed_stats(v, "both")
    np.testing.assert_allclose(s.rstd_pct, np_eq25(v.reshape(120, 3, 5), 0)[1], rtol=RTOL)
    with pytest.raises(AeroderivError, match="over"):
        seed_stats(v, "iterations")


@pytest.mark.slow
def test_constants_and_reconstruction(data):
    X, Y = data
    D = np.random.default_rng(2).normal(size=(50, 3, 5))
    C0 = np.asarray(constants(D, X, Y))
    want = np.stack([Y[k] - D[k] @ X[k] for k in range(50)])
    np.testing.assert_allclose(C0, want, rtol=0, atol=RTOL * np.abs(Y).max())
    # per-sample derivatives and constants give back the measured coefficients
    np.testing.assert_allclose(reconstruct(D, C0, X), Y, rtol=0, atol=RTOL * np.abs(Y).max())
    # averaged values (Figs. 8-13)
    Dm, cm = D.mean(0), C0.mean(0)
    np.testing.assert_allclose(reconstruct(Dm, cm, X), cm + X @ Dm.T, rtol=0, atol=RTOL)
    np.testing.assert_allclose(reconstruct_linear(cm, Dm, X), cm + X @ Dm.T, rtol=0, atol=RTOL)
    # a stack of seeds, and a model (its PDM derivatives)
    Ds = np.stack([D, 2 * D])
    np.testing.assert_allclose(constants(Ds, X, Y)[1], Y - np.einsum("kji,ki->kj", 2 * D, X), rtol=0, atol=RTOL)
    model = model_for(data)
    np.testing.assert_array_equal(constants(model, X, Y), constants(pdm(model, X), X, Y))
    seeds = model_for(data, seeds=2)
    np.testing.assert_array_equal(constants(seeds, X, Y), constants(pdm_seeds(seeds, X), X, Y))
    with pytest.raises(AeroderivError, match="do not conform"):
        constants(D[:, :2], X, Y)
    with pytest.raises(AeroderivError, match="do not conform"):
        reconstruct(Dm[:, :4], cm, X)


@pytest.mark.slow
def test_results_table_keys_values_json(data):
    X, Y = data
    model = model_for(data)
    D = np.asarray(pdm(model, X))
    C0 = np.asarray(constants(D, X, Y))
    table = results_table(D, C0, INPUTS, OUTPUTS)
    assert list(table) == lateral_keys()
    avg, rstd = np_eq25(D, 0)
    cavg, crstd = np_eq25(C0, 0)
    assert table["Cl_p"]["avg"] == pytest.approx(avg[1, 1], rel=RTOL)
    assert table["Cn_r"]["rstd_pct"] == pytest.approx(rstd[2, 2], rel=RTOL)
    assert table["CY_0"]["avg"] == pytest.approx(cavg[0], rel=RTOL)
    assert table["Cn_0"]["rstd_pct"] == pytest.approx(crstd[2], rel=RTOL)
    assert json.loads(json.dumps(table, allow_nan=False)) == table
    assert all(type(e["avg"]) is float for e in table.values())
    # seeds: pooled over seeds and samples, or the spread of the seeds' averages
    Ds = np.stack([D, 1.1 * D])
    Cs = np.stack([C0, C0])
    pooled = results_table(Ds, Cs, INPUTS, OUTPUTS)
    assert pooled["Cl_p"]["rstd_pct"] == pytest.approx(np_eq25(Ds.reshape(100, 3, 5), 0)[1][1, 1], rel=RTOL)
    spread = results_table(Ds, Cs, INPUTS, OUTPUTS, over="seeds")
    assert spread["Cl_p"]["avg"] == pytest.approx(1.05 * avg[1, 1], rel=RTOL)
    assert spread["Cl_p"]["rstd_pct"] == pytest.approx(100 * 0.05 / 1.05, rel=1e-9)
    # a zero average has no finite RSTD: None, still valid JSON
    zero = results_table(np.zeros((3, 3, 5)), np.zeros((3, 3)), INPUTS, OUTPUTS)
    assert zero["CY_beta"] == {"avg": 0.0, "rstd_pct": None}
    with pytest.raises(AeroderivError, match="do not fit"):
        results_table(D, C0, INPUTS[:4], OUTPUTS)
    with pytest.raises(AeroderivError, match="seed"):
        results_table(Ds, Cs, INPUTS, OUTPUTS, over="samples")
    assert derivative_keys(INPUTS, OUTPUTS)[1] == ["Cl_beta", "Cl_p", "Cl_r", "Cl_da", "Cl_dr"]
    assert truth_table({"CY_beta": -1.0483}) == {"CY_beta": {"avg": -1.0483, "rstd_pct": None}}


def test_reconstruct_from_table_is_the_linear_model(data):
    X, _ = data
    coef = np.arange(15.0).reshape(3, 5) / 10
    c0 = np.array([0.1, -0.2, 0.3])
    table = {}
    for j, o in enumerate(OUTPUTS):
        table[f"{o}_0"] = {"avg": c0[j], "rstd_pct": None}
        for i, name in enumerate(["beta", "p", "r", "da", "dr"]):
            table[f"{o}_{name}"] = {"avg": coef[j, i], "rstd_pct": 1.0}
    got = reconstruct_from_table(table, X, INPUTS, OUTPUTS)
    np.testing.assert_allclose(got, c0 + X @ coef.T, rtol=0, atol=RTOL)
    del table["Cn_dr"]
    with pytest.raises(AeroderivError, match="Cn_dr"):
        reconstruct_from_table(table, X, INPUTS, OUTPUTS)


@pytest.mark.slow
def test_method_tables_equal_their_parts(data):
    X, Y = data
    model = model_for(data, layout="joint")
    tabs = method_tables(model, X, Y, methods=("PDM", "delta"))
    D = pdm(model, X)
    assert tabs["PDM"] == results_table(D, constants(D, X, Y), INPUTS, OUTPUTS)
    Dd = delta_method(model, X)
    assert tabs["delta"] == results_table(Dd, constants(Dd, X, Y), INPUTS, OUTPUTS)
    seeds = model_for(data, seeds=3)
    tabs = method_tables(seeds, X, Y, methods=("PDM", "delta", "zero", "modified_delta"))
    Ds = pdm_seeds(seeds, X)
    assert tabs["PDM"] == results_table(Ds, constants(Ds, X, Y), INPUTS, OUTPUTS)
    assert set(tabs) == {"PDM", "delta", "zero", "modified_delta"}
    # the seeds' delta table pools each member's own delta derivatives
    members = [seeds.replace(params=jax.tree_util.tree_map(lambda w: w[s], seeds.params)) for s in range(3)]
    Dd = np.stack([np.asarray(delta_method(m, X)) for m in members])
    # the vmapped delta method is another XLA program than one member's: each difference quotient
    # within 64 eps max|N| / h of exact (tests/test_delta.py's rounding_tol: two outputs, each
    # within ~64 eps |N|, over the step h), and so is their mean
    h_p = float(np.asarray(default_steps(members[0]))[1])
    n_max = max(float(np.abs(np.asarray(predict_batch(m, jnp.asarray(X)))).max()) for m in members)
    assert abs(tabs["delta"]["Cl_p"]["avg"] - Dd[:, :, 1, 1].mean()) <= 2 * 64 * EPS * n_max / h_p
    with pytest.raises(AeroderivError, match="method"):
        method_tables(model, X, Y, methods=("PDM", "OEM"))
    with pytest.raises(AeroderivError, match="Y has shape"):
        method_tables(model, X, Y[:, :2])


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["joint", "per_output"])
def test_derivative_rms_history_from_kept_iterates(data, layout):
    X, _ = data
    base = model_for(data, layout)
    iterates = [model_for(data, layout, key=k).params for k in range(4)]
    snaps = jax.tree_util.tree_map(lambda *w: jnp.stack(w), *iterates)  # (kept iterations, ...)
    rms = np.asarray(derivative_rms_history(base, snaps, X))
    assert rms.shape == (4, 3, 5)
    for t, p in enumerate(iterates):
        D = np.asarray(pdm(base.replace(params=p), X))
        np.testing.assert_allclose(rms[t], np.sqrt(np.mean(D**2, axis=0)), rtol=RTOL)
    # the kept-iteration axis behind a seed axis, as a vmapped trainer may return it
    seeds = jax.tree_util.tree_map(lambda w: jnp.stack([w, 2 * w]), snaps)  # (seeds, iterations, ...)
    rs = np.asarray(derivative_rms_history(base, seeds, X, iter_axis=1))
    assert rs.shape == (4, 2, 3, 5)
    np.testing.assert_allclose(rs[:, 0], rms, rtol=RTOL)
    with pytest.raises(AeroderivError, match="iterations"):
        derivative_rms_history(base, base.params, X)
    # the mean beside the RMS, from the same one-iterate-at-a-time pass
    avg, rms2 = (np.asarray(a) for a in derivative_history(base, seeds, X, iter_axis=1))
    np.testing.assert_array_equal(rms2, rs)
    for t, p in enumerate(iterates):
        for s, f in enumerate((1.0, 2.0)):
            q = jax.tree_util.tree_map(lambda w: f * w, p)
            D = np.asarray(pdm(base.replace(params=q), X))
            np.testing.assert_allclose(avg[t, s], np.mean(D, axis=0), rtol=RTOL, atol=1e-12)


def parse_markdown(md):
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in md.strip().splitlines()]
    return rows[0], rows[1], {r[0]: r[1:] for r in rows[2:]}


def test_table2_markdown_layout():
    keys = lateral_keys()
    pdm_t = {k: {"avg": -0.1 * i - 0.00004, "rstd_pct": 1.68 + i} for i, k in enumerate(keys)}
    eem_t = {k: {"avg": 0.2 * i, "rstd_pct": 0.5} for i, k in enumerate(keys)}
    truth = truth_table({"Cl_p": -0.7557})
    paper = {"EEM": {"Cl_p": {"avg": 1.5, "rstd_pct": 0.30}}}
    head, align, rows = parse_markdown(table2_markdown({"PDM": pdm_t, "EEM": eem_t, "truth": truth}, paper=paper))
    assert head == [
        "Parameter", "PDM AVG", "PDM RSTD %", "EEM AVG", "EEM RSTD %",
        "EEM paper AVG", "EEM paper RSTD %", "EEM \u0394AVG", "truth AVG", "truth RSTD %",
    ]  # fmt: skip
    assert align[0] == "---" and set(align[1:]) == {"---:"}
    assert list(rows) == keys  # Table 2's order
    i = keys.index("Cl_p")
    assert rows["Cl_p"] == [
        f"{-0.1 * i - 0.00004:.4f}", f"{1.68 + i:.2f}", f"{0.2 * i:.4f}", "0.50",
        "1.5000", "0.30", f"{0.2 * i - 1.5:.4f}", "-0.7557", "\u2014",
    ]  # fmt: skip
    assert rows["CY_beta"][4:7] == ["\u2014"] * 3  # no paper value, no truth
    # rows and digits on request
    _, _, rows = parse_markdown(table2_markdown({"PDM": pdm_t}, keys=["Cn_r", "CY_0"], digits=6))
    assert list(rows) == ["Cn_r", "CY_0"] and rows["CY_0"][0] == "-0.000040"
    head, _, rows = parse_markdown(results_markdown({"CL_alpha": {"avg": 5.226, "rstd_pct": 0.61}}))
    assert head == ["Parameter", "AVG", "RSTD %"] and rows == {"CL_alpha": ["5.2260", "0.61"]}
    with pytest.raises(AeroderivError, match="paper"):
        table2_markdown({"PDM": pdm_t}, paper={"EEM": eem_t})
    with pytest.raises(AeroderivError, match="not a number"):
        results_markdown({"CY_0": {"avg": "x", "rstd_pct": 1}})


@pytest.mark.slow
def test_rms_history_reads_the_trainers_snapshots(data):
    """The layout TrainResult.snapshots has (batch..., n_snapshots, ...): iterate 0 is the initial
    params, the last one the final params (keep_every divides the iterations)."""
    train = pytest.importorskip("aeroderiv_jax.train").train
    X, Y = data
    model = model_for(data)
    Xn = np.asarray(model.x_scaling.norm_lo) + (X - np.asarray(model.x_scaling.lo)) * 1.8 / np.ptp(X, axis=0)
    Yn = np.asarray(model.y_scaling.norm_lo) + (Y - np.asarray(model.y_scaling.lo)) * 1.8 / np.ptp(Y, axis=0)
    res = train(model.params, Xn, Yn, method="gd", max_iters=10, batch="outputs", keep_every=5, gtol=0.0)
    rms = np.asarray(derivative_rms_history(model, res.snapshots, X, iter_axis=1))
    assert rms.shape == (3, 3, 5) and list(res.snapshot_iters) == [0, 5, 10]
    for t, p in [(0, model.params), (2, res.params)]:
        D = np.asarray(pdm(model.replace(params=p), X))
        np.testing.assert_allclose(rms[t], np.sqrt(np.mean(D**2, axis=0)), rtol=RTOL)
    assert not np.allclose(rms[0], rms[2])  # training moved the derivatives
