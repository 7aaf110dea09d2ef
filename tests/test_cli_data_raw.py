"""``aeroderiv data raw``: a CSV of raw sensor channels through the coefficient chain from the
command line; and the traps a new user meets first (options before the files, a directory for a
file, the file named as typed, a repeated time stamp)."""

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from aeroderiv_jax import ATTAS, AeroderivError
from aeroderiv_jax.cli import main
from aeroderiv_jax.flight import (
    FlightData,
    attas_dir,
    coefficients_from_raw,
    read_csv,
    read_matrix,
    read_sidecar,
    write_csv,
)
from aeroderiv_jax.sim import ATTAS_DERIVATIVES, NoiseSpec, manoeuvres_by_name, simulate_flight

COLUMNS = "t alpha beta V p q r phi theta da de dr qbar pstar qstar rstar ax ay az ay_acc CX CY CZ CD CL Cl Cm Cn".split()


def _cli(*args, cwd):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    return subprocess.run([sys.executable, "-m", "aeroderiv_jax", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def sensors_csv(tmp_path_factory):
    """A simulated bank-to-bank and rudder doublet with biased gyros, written with its sidecar (as 'aeroderiv
    simulate' writes it)."""
    d = tmp_path_factory.mktemp("raw")
    spec = NoiseSpec(bias={"p": 0.004, "q": -0.002, "ay_acc": 0.03})
    fd = simulate_flight(noise=spec, manoeuvres=manoeuvres_by_name(["ail", "rud"]), name="sensors")
    out = d / "sensors.csv"
    write_csv(out, fd, sidecar=True)
    return out


@pytest.mark.slow
def test_data_raw_subprocess_equals_the_library_chain(sensors_csv):
    d = sensors_csv.parent
    r = _cli("data", "raw", sensors_csv.name, "-o", "flight.csv", cwd=d)
    assert r.returncode == 0, r.stderr
    assert "wrote flight.csv" in r.stdout and "biases: the sidecar's" in r.stdout
    got = read_csv(d / "flight.csv")
    assert list(got.channels) == COLUMNS[1:]
    raw = read_csv(sensors_csv)
    ref = coefficients_from_raw(raw, ATTAS, biases=raw.meta["biases"], flow_at="noseboom")
    for c in COLUMNS[1:]:
        np.testing.assert_array_equal(got[c], ref[c], err_msg=c)
    np.testing.assert_array_equal(got["ay_acc"], raw["ay_acc"] - 0.03)  # the sidecar's bias
    # the biases of the sidecar were removed: the rates are the true ones
    np.testing.assert_allclose(got["p"], raw["p_true"], rtol=0, atol=1e-15)
    side = read_sidecar(d / "flight.csv")
    assert side["truth"] == dict(ATTAS_DERIVATIVES)  # the simulated answer travels on
    assert side["preprocessing"]["biases"] == {"p": 0.004, "q": -0.002, "ay_acc": 0.03}
    assert side["aircraft"]["moment_ref_length"] == 10.75
    assert side["sources"][0]["path"] == sensors_csv.name
    # then the EEM reads it like any flight CSV
    r = _cli("eem", "flight.csv", "--lateral-only", cwd=d)
    assert r.returncode == 0 and "Cn_dr" in r.stdout, r.stderr


@pytest.mark.slow
def test_data_raw_options_and_bad_input(sensors_csv, tmp_path, capsys):
    out = tmp_path / "f.csv"
    assert main(["data", "raw", str(sensors_csv), "-o", str(out), "--biases", "none",
                 "--chain", "matched"]) == 0
    assert "biases: none" in capsys.readouterr().out
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["preprocessing"]["biases"] == {} and side["preprocessing"]["chain"] == "matched"
    b = tmp_path / "b.json"
    b.write_text(json.dumps({"p": 0.004}))
    assert main(["data", "raw", str(sensors_csv), "-o", str(out), "--force", "--biases", str(b)]) == 0
    capsys.readouterr()
    # a CSV without the raw channels: one line naming the file and what is missing
    cg = tmp_path / "cg.csv"
    write_csv(cg, FlightData(0.04 * np.arange(20), {"alpha": np.full(20, 0.05), "V": np.full(20, 100.0)}))
    assert main(["data", "raw", str(cg), "-o", str(tmp_path / "y.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(cg) in err and "ax_acc" in err and "thrust_l" in err
    assert main(["data", "raw", str(tmp_path), "-o", str(tmp_path / "y.csv")]) == 2
    assert "is a directory" in capsys.readouterr().err
    # a CSV given to 'data attas' points to 'data raw'
    assert main(["data", "attas", str(sensors_csv), "-o", str(tmp_path / "z.csv")]) == 2
    assert "aeroderiv data raw" in capsys.readouterr().err


def _fake_record(n=40):
    m = np.zeros((n, 45))
    m[:, 0] = 0.04 * np.arange(n)
    m[:, 14] = 100.0  # V_nb
    m[:, 33] = 0.73  # rho
    return m


def test_options_before_the_files(tmp_path, capsys):
    """argparse's greedy positionals: 'data attas --data-dir DIR FILE -o X' must parse."""
    np.savetxt(tmp_path / "rec.asc", _fake_record())
    out = tmp_path / "o.csv"
    rc = main(["data", "attas", "--data-dir", str(tmp_path), "rec.asc", "-o", str(out)])
    assert rc == 0 and out.is_file()
    rc = main(["data", "attas", "-o", str(tmp_path / "o2.csv"), "--data-dir", str(tmp_path), "rec.asc",
               "--chain", "matched"])
    assert rc == 0
    capsys.readouterr()


def test_options_before_the_files_on_the_records(attas_path, tmp_path):
    out = tmp_path / "elv.csv"
    assert main(["data", "attas", "--data-dir", str(attas_path), "fAttasElv1.mat", "-o", str(out)]) == 0
    assert read_csv(out).n_samples == 626


def test_a_directory_is_not_a_file(tmp_path):
    with pytest.raises(AeroderivError, match="is a directory"):
        read_csv(tmp_path)
    with pytest.raises(AeroderivError, match="is a directory"):
        read_matrix(tmp_path)
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(AeroderivError, match="is a file, not a directory"):
        attas_dir(f)


def test_messages_name_the_file_as_typed(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    os.mkdir("data")
    write_csv("data/missing_dr.csv", FlightData(0.04 * np.arange(30), {
        "beta": 0.01 * np.sin(np.arange(30)), "pstar": 0.01 * np.cos(np.arange(30)),
        "rstar": 0.01 * np.sin(2.0 * np.arange(30)), "da": 0.01 * np.cos(3.0 * np.arange(30)),
        "CY": 0.01 * np.sin(np.arange(30)), "Cl": np.cos(np.arange(30)), "Cn": np.sin(np.arange(30)),
    }))
    assert read_csv("data/missing_dr.csv").name == os.path.join("data", "missing_dr.csv")
    assert main(["eem", "data/missing_dr.csv"]) == 2
    err = capsys.readouterr().err
    assert "data/missing_dr.csv: " in err and "'dr'" in err


def test_repeated_time_warns_with_file_and_line(tmp_path):
    p = tmp_path / "dup.csv"
    p.write_text("t,alpha\n0.0,0.1\n0.04,0.1\n0.04,0.1\n0.08,0.1\n")
    with pytest.warns(UserWarning, match=r"dup\.csv: line 4: time 0\.04 repeats"):
        f = read_csv(p)
    assert f.segments == (0, 2)
    q = tmp_path / "ok.csv"
    q.write_text("t,alpha\n0.0,0.1\n0.04,0.1\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_csv(q)


@pytest.mark.slow
def test_cli_prints_a_warning_as_one_line(tmp_path):
    """A warning raised under a command reaches the user as one line naming the command."""
    p = tmp_path / "dup.csv"
    rows = ["t,beta,pstar,rstar,da,dr,CY,Cl,Cn"]
    rng = np.random.default_rng(0)
    times = [0.0, 0.04, 0.04] + [0.04 * k for k in range(2, 40)]
    for t in times:
        v = rng.normal(size=8) * 0.01
        rows.append(",".join([repr(t)] + [repr(float(x)) for x in v]))
    p.write_text("\n".join(rows) + "\n")
    r = subprocess.run([sys.executable, "-m", "aeroderiv_jax", "eem", str(p)], capture_output=True,
                       text=True, cwd=tmp_path, timeout=300)
    warn = [ln for ln in r.stderr.splitlines() if "repeats" in ln]
    assert r.returncode == 0, r.stderr
    assert warn == [f"aeroderiv eem: warning: {p}: line 4: time 0.04 repeats the previous row's; "
                    "a new segment starts there"]
    assert "Traceback" not in r.stderr and "warnings.warn" not in r.stderr
