"""Multi-seed studies: the fused kernel against Eq. 15 by autodiff, vmapped against sequential,
sharded against unsharded (4 host devices, in a subprocess), failures reported per seed,
statistics over seeds against a NumPy transcription, chunks, Ctrl-C, the CLI."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax.fitting import FitConfig, init_seed_params
from aeroderiv_jax.nn import fit_scaling, init_network, predict, scale
from aeroderiv_jax.study import (
    StudyConfig,
    fig_seed_bands,
    fig_seed_spread,
    fig_study_costs,
    fused_cost,
    init_study_params,
    seed_keys,
    seed_mesh,
    seed_statistics,
    study,
    study_json,
    study_summary,
)
from aeroderiv_jax.train import Status, cost, train

EPS = float(np.finfo(np.float64).eps)
INPUTS = ("beta", "pstar", "da")
OUTPUTS = ("Cl", "Cn")
# a short run: SCG's finite-difference curvature (sigma / |p| steps) amplifies rounding
# differences from one iteration to the next; after 6 iterations they stay far below 1e-9
CFG = StudyConfig(inputs=INPUTS, outputs=OUTPUTS, arch="per_output:4", iterations=6)
REL = 1e-9  # the study's promise: vmapped == sequential, sharded == unsharded, to 1e-9 relative


def _data(n=120, seed=0):
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.05, 0.05, n), rng.uniform(-0.2, 0.2, n)])
    Cl = -0.11 * X[:, 0] - 0.75 * X[:, 1] - 0.19 * X[:, 2] + 2.0 * X[:, 0] ** 2
    Cn = 0.26 * X[:, 0] - 0.09 * X[:, 1] - 0.01 * X[:, 2] - 3.0 * X[:, 0] * X[:, 2]
    return X, np.column_stack([Cl, Cn]) + 1e-4 * rng.standard_normal((n, 2))


@pytest.fixture(scope="module")
def data():
    return _data()


def _rel(a, b):
    """Largest norm-wise relative difference over the seeds and weight matrices of two stacks."""
    out = 0.0
    for x, y in zip(a, b):
        x, y = np.asarray(x), np.asarray(y)
        for s in range(x.shape[0]):
            out = max(out, float(np.linalg.norm(x[s] - y[s]) / np.linalg.norm(y[s])))
    return out


# ----------------------------------------------------------------------------- the kernel


@pytest.mark.parametrize("sizes", [(5, 1, 13, 1), (3, 20, 6, 2)])
@pytest.mark.slow
def test_fused_cost_equals_eq15_and_its_autodiff_gradient(sizes):
    """fused_cost on transposed data against train.cost (nn.forward + jax.grad): the paper's
    5-1-13-1 and two hidden layers, one wider than the unrolled contraction (20 > 16)."""
    rng = np.random.default_rng(1)
    P = 200
    Xn = rng.uniform(-0.9, 0.9, (P, sizes[0]))
    Yn = rng.uniform(-0.9, 0.9, (P, sizes[-1]))
    params = init_network(jax.random.PRNGKey(3), sizes)
    gain = 1.3
    v1, g1 = jax.value_and_grad(fused_cost(gain))(params, jnp.asarray(Xn.T), jnp.asarray(Yn.T))
    v2, g2 = jax.value_and_grad(cost)(params, jnp.asarray(Xn), jnp.asarray(Yn), gain)
    # both sum the same P products in different orders: rounding differs by at most ~P eps
    tol = P * EPS
    assert abs(float(v1) - float(v2)) <= tol * abs(float(v2))
    for a, b in zip(g1, g2):
        assert float(jnp.linalg.norm(a - b)) <= tol * float(jnp.linalg.norm(b))


@pytest.mark.slow
def test_init_matches_fitting(data):
    """Seed i of a study starts where seed i of `aeroderiv fit` starts (same keys, same draws)."""
    layout, sizes, p_fit = init_seed_params(FitConfig(arch="paper", seeds=3, seed=7), 5, 3)
    p_study = init_study_params(seed_keys(7, 3), layout, sizes, 3)
    for a, b in zip(p_fit, p_study):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ----------------------------------------------------------------------------- equalities


@pytest.mark.slow
def test_vmapped_equals_sequential_seed_by_seed(data):
    keys = seed_keys(0, 3)
    vm = study(keys, data, CFG.replace(block=3), statistics=False)  # one vmapped block of 3 seeds
    assert vm.block == 3 and vm.n_devices == 1
    for s in range(3):
        one = study(keys[s:s + 1], data, CFG, statistics=False)
        assert _rel([w[s:s + 1] for w in vm.model.params], one.model.params) <= REL
        np.testing.assert_allclose(vm.history[s], one.history[0], rtol=REL)
        np.testing.assert_array_equal(vm.status[s], one.status[0])


@pytest.mark.slow
def test_study_equals_train_seed_by_seed(data):
    """The study's loop (autodiff kernel) against `train`, the project's one entry point, run
    one seed after another: an independent driver of the same SCG."""
    X, Y = data
    keys = seed_keys(1, 2)
    res = study(keys, data, CFG.replace(kernel="autodiff"), statistics=False)
    Xn = scale(fit_scaling(X), jnp.asarray(X))
    Yn = scale(fit_scaling(Y), jnp.asarray(Y))
    p0 = init_study_params(keys, "per_output", res.sizes, 2)
    for s in range(2):
        tr = train(tuple(w[s] for w in p0), Xn, Yn, max_iters=CFG.iterations, batch="outputs")
        assert _rel([np.asarray(w)[None] for w in tr.params], [w[s:s + 1] for w in res.model.params]) <= REL
        np.testing.assert_allclose(res.cost[s], tr.cost, rtol=REL)
        np.testing.assert_array_equal(res.iterations[s], tr.iterations)


@pytest.mark.slow
def test_chunked_run_equals_one_chunk(data):
    keys = seed_keys(2, 3)
    a = study(keys, data, CFG, statistics=False)
    b = study(keys, data, CFG.replace(chunk=2), statistics=False)
    for x, y in zip(a.model.params, b.model.params):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_array_equal(a.history, b.history)


@pytest.mark.slow
def test_sharded_equals_unsharded_on_four_host_devices(tmp_path):
    """XLA_FLAGS must be set before jax is imported: the run happens in a fresh interpreter."""
    script = textwrap.dedent(f"""
        import json, sys
        import jax, numpy as np
        jax.config.update("jax_enable_x64", True)
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_study import CFG, _data, _rel
        from aeroderiv_jax.study import seed_keys, seed_mesh, study
        data = _data()
        keys = seed_keys(5, 6)  # 6 seeds on 4 devices: padded to 8, the copies dropped
        out = {{"devices": len(jax.devices())}}
        ref = study(keys, data, CFG, mesh=None, statistics=False)
        for block in (1, 2):  # 2: one vmapped block of both local seeds per device
            sh = study(keys, data, CFG.replace(block=block), mesh=seed_mesh(), statistics=False)
            out[f"n_devices_{{block}}"] = sh.n_devices
            out[f"rel_{{block}}"] = _rel(sh.model.params, ref.model.params)
            out[f"hist_{{block}}"] = float(np.nanmax(np.abs(sh.history - ref.history) / np.abs(ref.history)))
            out[f"status_{{block}}"] = bool((sh.status == ref.status).all())
            out[f"shape_{{block}}"] = list(sh.model.params[0].shape)
        auto = study(keys, data, CFG, statistics=False)  # mesh="auto": every device
        out["auto_devices"] = auto.n_devices
        out["auto_rel"] = _rel(auto.model.params, ref.model.params)
        print(json.dumps(out))
    """)
    # the caller's XLA flags (e.g. --xla_cpu_max_isa, tests/README.md) come along; 4 devices added
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if "device_count" not in f]
    env = dict(os.environ, XLA_FLAGS=" ".join(flags + ["--xla_force_host_platform_device_count=4"]),
               JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env,
                          timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["devices"] == 4
    for block in (1, 2):
        assert out[f"n_devices_{block}"] == 4
        assert out[f"shape_{block}"][0] == 6
        assert out[f"rel_{block}"] <= REL
        assert out[f"hist_{block}"] <= REL
        assert out[f"status_{block}"]
    assert out["auto_devices"] == 4 and out["auto_rel"] <= REL


# ----------------------------------------------------------------------------- failures


@pytest.mark.slow
def test_a_failing_seed_is_reported_not_fatal(data):
    keys = seed_keys(3, 3)
    clean = study(keys, data, CFG)
    layout, sizes = clean.layout, clean.sizes
    p0 = [np.array(w) for w in init_study_params(keys, layout, sizes, 2)]
    p0[0][1, 0, 0, 0] = np.nan  # seed 1, network Cl: NaN weight -> NaN cost at the start
    res = study(keys, data, CFG, init_params=tuple(p0))
    assert res.status[1, 0] == Status.NONFINITE
    assert res.status[1, 1] != Status.NONFINITE  # its Cn network trains on
    assert list(res.ok) == [True, False, True]
    assert [f["seed"] for f in res.failures] == [1]
    assert res.failures[0]["status"] == "NONFINITE" and res.failures[0]["networks"] == ["Cl"]
    # the other seeds are untouched by the failure (each a block of its own: same program)
    for s in (0, 2):
        for a, b in zip(res.model.params, clean.model.params):
            np.testing.assert_array_equal(np.asarray(a)[s], np.asarray(b)[s])
    # the statistics use the ok seeds only: the same weights, but the PDM of 2 seeds is another
    # XLA program than that of 3 (the vmapped shapes differ); each within 1e3 eps of its largest
    # entry of exact, as in tests/test_pdm.py (RTOL: sums of <= 15 products of <= 8 factors)
    assert list(res.stats.seeds) == [0, 2]
    D = clean.stats.derivs[[0, 2]]
    np.testing.assert_allclose(res.stats.derivs, D, rtol=0, atol=2 * 1e3 * EPS * np.abs(D).max())
    doc = json.loads(json.dumps(study_json(res)))
    assert doc["n_ok"] == 2 and doc["failures"][0]["seed"] == 1
    assert doc["seeds"][1]["status"][0] == "NONFINITE"


@pytest.mark.slow
def test_every_seed_diverging_is_reported(data):
    cfg = CFG.replace(arch="joint:4", method="gd", method_options=(("learning_rate", 1e4),))
    res = study(seed_keys(0, 2), data, cfg)
    assert not res.ok.any()
    assert set(res.status.tolist()) <= {int(Status.DIVERGED), int(Status.NONFINITE)}
    assert len(res.failures) == 2 and res.stats is None
    assert study_summary(res) == []
    assert json.loads(json.dumps(study_json(res)))["tables"] is None


@pytest.mark.slow
def test_interrupt_between_chunks_returns_the_last_chunk(data):
    keys = seed_keys(2, 3)
    full = study(keys, data, CFG, statistics=False)
    seen = []

    def stop_at_4(k, cost_, status_):
        seen.append(k)
        assert cost_.shape == (3, 2) and status_.shape == (3, 2)
        if k >= 4:
            raise KeyboardInterrupt

    res = study(keys, data, CFG.replace(chunk=2), callback=stop_at_4, statistics=False)
    assert seen == [2, 4] and res.interrupted
    assert (res.status == Status.INTERRUPTED).all() and (res.iterations == 4).all()
    np.testing.assert_array_equal(res.history[..., :5], full.history[..., :5])
    assert np.isnan(res.history[..., 5:]).all()
    np.testing.assert_array_equal(res.cost, full.history[..., 4])


# ----------------------------------------------------------------------------- statistics


@pytest.mark.slow
def test_seed_statistics_against_numpy(data):
    X, Y = data
    res = study(seed_keys(4, 3), data, CFG.replace(percentiles=(10.0, 50.0, 90.0)))
    st = res.stats
    D = st.derivs
    assert D.shape == (3, X.shape[0], 2, 3)
    # the PDM it rests on, at one seed and sample, against central differences of predict
    m1 = res.seed_model(1)
    k = 17
    h = 1e-6 * (X.max(0) - X.min(0))
    for i in range(3):
        e = np.zeros(3)
        e[i] = h[i]
        fd = (np.asarray(predict(m1, X[k] + e)) - np.asarray(predict(m1, X[k] - e))) / (2 * h[i])
        np.testing.assert_allclose(D[1, k, :, i], fd, rtol=1e-6, atol=1e-9)
    # constants C0 = C - sum_i dC/dx_i x_i, then Eq. 25 three ways (population std)
    C = Y[None] - np.einsum("skji,ki->skj", D, X)
    np.testing.assert_allclose(st.constants, C, rtol=1e-12, atol=1e-15)
    per_seed = D.mean(axis=1)
    np.testing.assert_allclose(st.per_seed_avg, per_seed, rtol=1e-12)
    np.testing.assert_allclose(st.per_seed_rstd, 100 * D.std(axis=1) / np.abs(per_seed), rtol=1e-12)
    np.testing.assert_allclose(st.seed_avg, per_seed.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(st.seed_std, per_seed.std(axis=0), rtol=1e-12)
    np.testing.assert_allclose(st.seed_rstd, 100 * per_seed.std(axis=0) / np.abs(per_seed.mean(axis=0)), rtol=1e-12)
    np.testing.assert_allclose(st.seed_bands, np.percentile(per_seed, [10, 50, 90], axis=0), rtol=1e-12)
    np.testing.assert_allclose(st.pooled_avg, D.mean(axis=(0, 1)), rtol=1e-12)
    np.testing.assert_allclose(st.pooled_rstd, 100 * D.std(axis=(0, 1)) / np.abs(D.mean(axis=(0, 1))), rtol=1e-12)
    np.testing.assert_allclose(st.sample_bands, np.percentile(D, [10, 50, 90], axis=0), rtol=1e-12)
    np.testing.assert_allclose(st.seed_const_avg, C.mean(axis=1).mean(axis=0), rtol=1e-12)
    # the tables carry the same numbers under the project's keys
    assert st.tables["pooled"]["Cn_da"]["avg"] == pytest.approx(D[:, :, 1, 2].mean(), rel=1e-12)
    assert st.tables["seeds"]["Cl_beta"]["rstd_pct"] == pytest.approx(float(st.seed_rstd[0, 0]), rel=1e-12)
    rows = {r["key"]: r for r in study_summary(res)}
    assert list(rows)[:4] == ["Cl_0", "Cl_beta", "Cl_p", "Cl_da"]
    assert rows["Cn_p"]["seeds_percentiles"]["p90"] == pytest.approx(float(st.seed_bands[2, 1, 1]), rel=1e-12)
    assert rows["Cl_da"]["samples_rstd_pct_median"] == pytest.approx(float(np.median(st.per_seed_rstd[:, 0, 2])), rel=1e-12)
    # the same function on a model built by hand gives the same statistics
    again = seed_statistics(res.model, X, Y, percentiles=(10.0, 50.0, 90.0))
    np.testing.assert_array_equal(again.seed_avg, st.seed_avg)


@pytest.mark.slow
def test_figures_and_json(data):
    import io

    res = study(seed_keys(4, 3), data, CFG)
    doc = json.loads(json.dumps(study_json(res)))
    assert doc["n_seeds"] == 3 and doc["layout"] == "per_output" and len(doc["seeds"]) == 3
    assert doc["config"]["arch"] == "per_output:4" and len(doc["summary"]) == 2 * (3 + 1)
    for fig in (fig_seed_spread(res), fig_seed_bands(res, pairs=[("Cl", "beta"), ("Cn", "da")]),
                fig_study_costs(res)):
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        assert buf.getvalue()[:4] == b"\x89PNG"
    with pytest.raises(AeroderivError, match="no derivative"):
        fig_seed_bands(res, pairs=[("CY", "beta")])


@pytest.mark.slow
def test_float32_study(data):
    res = study(seed_keys(0, 2), data, CFG.replace(dtype="float32", arch="joint:4"), statistics=False)
    assert res.model.params[0].dtype == np.float32 and res.history.dtype == np.float32
    assert res.ok.all()
    assert (res.cost < res.history[:, 0]).all()  # SCG steps only ever lower the cost


@pytest.mark.slow
def test_progress_bar(data, capsys):
    study(seed_keys(0, 3), data, CFG, progress=True, statistics=False)
    err = capsys.readouterr().err
    assert "study 3 seeds" in err and "6/6" in err


# ----------------------------------------------------------------------------- bad input


def test_bad_input_is_one_clear_error(data):
    X, Y = data
    keys = seed_keys(0, 2)
    with pytest.raises(AeroderivError, match="method='lm'"):
        StudyConfig(method="lm")
    with pytest.raises(AeroderivError, match="arch"):
        StudyConfig(arch="wide")
    with pytest.raises(AeroderivError, match="dtype"):
        StudyConfig(dtype="float16")
    with pytest.raises(AeroderivError, match="block"):
        StudyConfig(block=0)
    with pytest.raises(AeroderivError, match="iterations"):
        StudyConfig(iterations=-1)
    with pytest.raises(AeroderivError, match="keys"):
        study(np.zeros(3), data, CFG)
    with pytest.raises(AeroderivError, match="do not match"):
        study(keys, (X[:, :2], Y), CFG)
    Xbad = X.copy()
    Xbad[5, 1] = np.nan
    with pytest.raises(AeroderivError, match="'pstar'"):
        study(keys, (Xbad, Y), CFG)
    with pytest.raises(AeroderivError, match="seed_mesh"):
        study(keys, data, CFG, mesh=jax.sharding.Mesh(np.array(jax.devices()), ("x",)))
    with pytest.raises(AeroderivError, match="init_params"):
        study(keys, data, CFG, init_params=(np.zeros((2, 4, 1)),))
    with pytest.raises(AeroderivError, match="at least one seed"):
        seed_keys(0, 0)
    assert seed_mesh().axis_names == ("seeds",)


# ----------------------------------------------------------------------------- CLI


def _flight_csv(tmp_path, data):
    from aeroderiv_jax.flight import FlightData, write_csv

    X, Y = data
    t = 0.04 * np.arange(X.shape[0])
    ch = {name: X[:, i] for i, name in enumerate(INPUTS)} | {name: Y[:, j] for j, name in enumerate(OUTPUTS)}
    return write_csv(tmp_path / "flight.csv", FlightData(t, ch, (0,), {}, "flight"))


@pytest.mark.slow
def test_cli_study(tmp_path, data, capsys):
    from aeroderiv_jax.cli import main

    path = _flight_csv(tmp_path, data)
    out = tmp_path / "out"
    argv = ["study", str(path), "--seeds", "3", "--seed", "4", "--iterations", "6", "--inputs",
            ",".join(INPUTS), "--outputs", ",".join(OUTPUTS), "--arch", "per_output:4",
            "--higher-order", "-o", str(out)]
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert "6/6" in cap.err and "wrote study.json" in cap.out
    for name in ("study.json", "study.md", "costs.png", "seed_spread.png", "seed_bands.png",
                 "model.npz", "higher_order.json", "higher_order_terms.png"):
        assert (out / name).is_file(), name
    doc = json.loads((out / "study.json").read_text())
    ref = study(seed_keys(4, 3), _data(), CFG)  # the CSV round trip keeps the data to the digit
    np.testing.assert_allclose(np.array(doc["seeds"][2]["final_cost"]), ref.cost[2], rtol=1e-12)
    assert doc["summary"][1]["key"] == "Cl_beta"
    assert doc["summary"][1]["seeds_avg"] == pytest.approx(float(ref.stats.seed_avg[0, 0]), rel=1e-9)
    assert doc["provenance"]["config"]["seeds"] == 3
    ho = json.loads((out / "higher_order.json").read_text())
    assert len(ho["terms"]) == 2 * 6 and ho["rank_one_hessians"] is False
    assert "| Cl_beta |" in (out / "study.md").read_text()
    # a second run refuses the non-empty directory; a bad architecture is one line, exit 2
    assert main(argv) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(["study", str(path), "--arch", "wide", "-o", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "arch='wide'" in err
