"""The fit, derive and reproduce commands run as a user runs them, good and bad input.

In-process through ``tests/_cli.run_cli`` (the same ``main`` a process runs, outputs captured);
one test runs a real process to check that the exit codes and the one-line errors are the
process's own.

Small sizes: two seeds, a few dozen iterations; the numbers are checked against the library
called in-process on the same files (and against the simulator's truth where it is meaningful).
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from _cli import run_cli


def aeroderiv(*args, cwd=None):
    return run_cli(*args, cwd=cwd)


def process(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "aeroderiv_jax", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=900)


def _one_line_error(r, *words):
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    for w in words:
        assert w in lines[0]


@pytest.fixture(scope="module")
def flight_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("flight")
    path = d / "flight.csv"
    r = process("simulate", "-o", path, "--seed", 3, "--noise", "none", "--manoeuvres", "ail,rud")
    assert r.returncode == 0, r.stderr
    return path


@pytest.mark.slow
def test_fit_then_derive(flight_csv, tmp_path):
    out = tmp_path / "fit"
    r = aeroderiv("fit", flight_csv, "--iterations", 60, "--seeds", 2, "-o", out)
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "derivatives.json").read_text())
    assert {"PDM", "delta", "EEM", "truth"} <= set(res)
    train = json.loads((out / "train.json").read_text())
    assert train["method"] == "scg" and len(train["final_cost"]) == 2
    assert train["compile_seconds"] > 0 and train["run_seconds"] > 0
    # the EEM on this noise-free twin recovers the truth (the coefficient chain is exercised)
    for k in ("Cn_beta", "CY_beta", "Cn_dr"):
        assert res["EEM"][k]["avg"] == pytest.approx(res["truth"][k]["avg"], rel=0.02)
    assert "provenance" in res and res["provenance"]["inputs"][0]["sha256"]

    # the library called in-process with the same configuration and seed writes the same numbers:
    # JSON floats are the shortest repr that reads back to the same float64, so the file loses
    # nothing and the comparison is exact
    from aeroderiv_jax._io import to_jsonable
    from aeroderiv_jax.fitting import FitConfig, fit_flight
    from aeroderiv_jax.flight import read_csv
    from aeroderiv_jax.report import fit_results

    fl = read_csv(flight_csv)
    lib = fit_results(fit_flight(fl, FitConfig(iterations=60, seeds=2)), fl, source=flight_csv)
    lib_doc = json.loads(json.dumps(to_jsonable(lib["derivatives.json"])))
    for k in ("PDM", "delta", "EEM", "truth", "R2_EEM", "moment_ref_length_m"):
        assert res[k] == lib_doc[k], k
    assert train["final_cost"] == json.loads(json.dumps(to_jsonable(lib["train.json"])))["final_cost"]
    assert (out / "derivatives.md").read_text() == lib["derivatives.md"]

    # the saved model applied to the same flight gives the same PDM table
    d_out = tmp_path / "derive"
    r = aeroderiv("derive", out / "model.npz", flight_csv, "-o", d_out)
    assert r.returncode == 0, r.stderr
    again = json.loads((d_out / "derivatives.json").read_text())
    for k, v in res["PDM"].items():
        assert again["PDM"][k]["avg"] == pytest.approx(v["avg"], rel=1e-12, abs=1e-15)
    assert again["outside_training_range"]["count"] == 0

    # determinism: the same command gives the same numbers
    out2 = tmp_path / "fit2"
    r = aeroderiv("fit", flight_csv, "--iterations", 60, "--seeds", 2, "-o", out2)
    assert r.returncode == 0, r.stderr
    res2 = json.loads((out2 / "derivatives.json").read_text())
    for m in ("PDM", "delta", "EEM"):
        assert res2[m] == res[m]

    # an existing output directory is not overwritten without --force
    before = (out / "derivatives.json").read_bytes()
    r = aeroderiv("fit", flight_csv, "--iterations", 5, "--seeds", 1, "-o", out)
    _one_line_error(r, str(out), "--force")
    assert (out / "derivatives.json").read_bytes() == before


@pytest.mark.slow
def test_derive_warns_outside_training_range(tmp_path, flight_csv):
    from aeroderiv_jax.cli._derive import outside_training_range
    from aeroderiv_jax.fitting import FitConfig, fit_flight
    from aeroderiv_jax.flight import read_csv

    fl = read_csv(flight_csv)
    fit = fit_flight(fl, FitConfig(iterations=5, seeds=1))
    X = fit.X.copy()
    X[3, 0] = fit.X[:, 0].max() + 1.0
    X[7, 4] = fit.X[:, 4].min() - 1.0
    mask = outside_training_range(fit.model, X)
    assert mask.sum() == 2 and mask[3, 0] and mask[7, 4]


@pytest.mark.slow
def test_a_real_process_keeps_the_contract(tmp_path, flight_csv):
    # (the fixture's `simulate` ran as a process and exited 0) bad input: exit 2, one line, no
    # traceback, no output folder, from the process itself
    r = process("fit", flight_csv, "--inputs", "beta,nosuch", "--iterations", 2, "-o", tmp_path / "o")
    _one_line_error(r, "nosuch")
    assert not (tmp_path / "o").exists()
    r = process("fit", flight_csv, "--no-such-option", "-o", tmp_path / "o3")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--no-such-option" in r.stderr


@pytest.mark.slow
def test_bad_input_is_one_line(tmp_path, flight_csv):
    r = aeroderiv("fit", tmp_path / "missing.csv", "-o", tmp_path / "o")
    _one_line_error(r, "missing.csv")
    r = aeroderiv("fit", flight_csv, "--inputs", "beta,nosuch", "--iterations", 2, "-o", tmp_path / "o2")
    _one_line_error(r, "nosuch")
    r = aeroderiv("fit", flight_csv, "--arch", "joint:x", "-o", tmp_path / "o3")
    _one_line_error(r, "arch='joint:x'")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a model")
    r = aeroderiv("derive", bad, flight_csv, "-o", tmp_path / "o4")
    _one_line_error(r, "bad.npz")
    r = aeroderiv("reproduce", "--attas", tmp_path / "nodata", "-o", tmp_path / "o5")
    _one_line_error(r, "nodata")
    assert not (tmp_path / "o5").exists()
    r = aeroderiv("reproduce", "--noise-draws", 2, "-o", tmp_path / "o6")
    _one_line_error(r, "--noise-draws")
    r = aeroderiv("reproduce", "--compare-seeds", -1, "-o", tmp_path / "o6")
    _one_line_error(r, "--compare-seeds")
    r = aeroderiv("reproduce", "--neural-oe", -1, "-o", tmp_path / "o6")
    _one_line_error(r, "--neural-oe")
    r = aeroderiv("reproduce", "--neural-oe", 5, "--no-oem", "-o", tmp_path / "o6")
    _one_line_error(r, "--no-oem")
    assert not (tmp_path / "o6").exists()


@pytest.mark.slow
def test_reproduce_twice_on_the_twin(tmp_path):
    args = ("reproduce", "--seeds", 1, "--iterations", 20, "--table1-iterations", 30, "--no-joint",
            "--noise-draws", 8)
    r1 = aeroderiv(*args, cwd=tmp_path)
    assert r1.returncode == 0, r1.stderr
    r2 = aeroderiv(*args, cwd=tmp_path)  # the default output is taken: a fresh one beside it
    assert r2.returncode == 0, r2.stderr
    first, second = tmp_path / "aeroderiv-reproduce", tmp_path / "aeroderiv-reproduce-2"
    for d in (first, second):
        for name in ("table1.json", "table2.json", "table2.md", "summary.json", "report.md",
                     "fig02_03_measured_vs_network.png", "fig08_13_reconstruction.png", "model.npz"):
            assert (d / name).is_file(), name
    t1 = json.loads((first / "table2.json").read_text())
    t2 = json.loads((second / "table2.json").read_text())
    assert t1 == t2  # same seed, same numbers
    assert set(t1) == {"PDM", "delta", "EEM", "truth", "PDM_exact_channels", "PDM_matched_chain",
                       "EEM_matched_chain", "OEM", "OEM_fit"}
    floor = json.loads((first / "noise_floor.json").read_text())
    assert floor["draws"] == 8 and floor["noise_seeds"] == list(range(1, 9))
    assert set(floor["paper"]) == set(floor["matched"]) and len(floor["paper"]) == 13
    assert all(v["std_pct"] > 0 for v in floor["paper"].values())
    tab1 = json.loads((first / "table1.json").read_text())
    assert set(tab1) == {"GD", "SCG"} and tab1["SCG"]["1"] is not None
    assert "finished in" in r1.stdout
    summary = json.loads((first / "summary.json").read_text())
    assert summary["provenance"]["seeds"] == [0]
    names = [c["check"] for c in summary["paper_checks"]["checks"]]
    for label in ("raw-sensor path, paper chain", "raw-sensor path, matched chain", "exact CG channels"):
        assert sum(f"PDM ({label}) " in n and n.endswith("within 1% of truth") for n in names) == 13
    assert sum(n.endswith("within 1% of truth or the noise bound") for n in names) == 26
    report = (first / "report.md").read_text()
    assert "## Preprocessing chain" in report and "## Against the truth" in report
    assert np.isfinite(summary["timings"]["total_seconds"])
