"""``aeroderiv oem`` run as a user runs it (the command's ``main`` in-process, outputs captured:
tests/_cli.py): FVSysID's TC01, TC27 from the record and from the project CSV, the unstable
aircraft, and bad input."""

import json

import pytest
from _cli import run_cli

from test_oem import TC01


def _run(*args, cwd):
    return run_cli("oem", *args, cwd=cwd)


@pytest.mark.slow
def test_tc01_estimates_json_and_output_dir(attas_path, tmp_path):
    out = tmp_path / "out.json"
    p = _run(attas_path / "fAttasAilRud1.asc", "--model", "lateral", "--json", out,
             "-o", tmp_path / "report", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    assert doc["model"] == "lateral" and doc["status"] == "converged" and doc["iterations"] == 6
    for name, (value, crb) in TC01.items():
        assert f"{doc['estimates'][name]:.6g}" == f"{value:.6g}", name
        assert f"{doc['std_errors'][name]:.3g}" == f"{crb:.3g}", name
    assert doc["det_R"] == pytest.approx(9.1702e-20, rel=1e-4)
    assert len(doc["det_R_history"]) == 7 and len(doc["segments"]) == 1
    assert "provenance" in doc and "std_errors_colored" not in doc
    assert "-2.04864" in p.stdout and "iteration  6" in p.stdout
    assert {f.name for f in (tmp_path / "report").iterdir()} == {"oem.json", "oem.md",
                                                                 "segment_0.png"}
    again = _run(attas_path / "fAttasAilRud1.asc", "--model", "lateral", "--json", out,
                 cwd=tmp_path)
    assert again.returncode == 2 and "exists" in again.stderr


def _one_line(p):
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    return p.stderr


@pytest.mark.slow
def test_bad_input_one_line(attas_path, tmp_path):
    rec = attas_path / "fAttasAilRud1.asc"
    err = _one_line(_run(rec, "--model", "lateral", "--fix", "L_q=1", cwd=tmp_path))
    assert "--fix" in err and "L_q" in err
    err = _one_line(_run(tmp_path / "nope.asc", "--model", "lateral", cwd=tmp_path))
    assert "nope.asc" in err and "not found" in err
    short = tmp_path / "short.asc"  # a record with too few channels
    short.write_text("\n".join(" ".join(f"{0.04 * i + j:.3f}" for j in range(12))
                               for i in range(20)) + "\n")
    err = _one_line(_run(short, "--model", "lateral", cwd=tmp_path))
    assert "short.asc" in err and "channels" in err
    csv = tmp_path / "flight.csv"  # a CSV without the channel ay
    names = ["t", "beta", "p", "r", "phi", "da", "dr", "V", "alpha", "theta", "q", "qbar",
             "ax", "az"]
    csv.write_text(",".join(names) + "\n" + "\n".join(
        ",".join(f"{0.04 * i:.2f}" if n == "t" else "100.0" if n in ("V", "qbar") else "0.01"
                 for n in names) for i in range(10)) + "\n")
    err = _one_line(_run(csv, "--model", "lateral_6dof", cwd=tmp_path))
    assert "flight.csv" in err and "ay" in err


def _data(*args, cwd):
    return run_cli("data", *args, cwd=cwd)


@pytest.mark.slow
@pytest.mark.real_data
def test_unstable_csv_and_methods(attas_path, tmp_path):
    """``data unstable`` writes t,dplt,w,q,de,az; ``oem --method stabilized`` gives FVSysID's
    TC09; plain output error exits 1 and says it is not a success."""
    from test_oem_unstable import FVSYSID

    csv = tmp_path / "u.csv"
    p = _data("unstable", attas_path / "unStabAC_sim.asc", "-o", csv, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    lines = csv.read_text().splitlines()
    assert lines[0] == "t,dplt,w,q,de,az" and len(lines) == 252
    out = tmp_path / "stab.json"
    p = _run(csv, "--model", "unstable_short_period", "--method", "stabilized", "--json", out,
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    assert doc["success"] and doc["stable"] is False and doc["iterations"] == 7
    for name, (value, crb) in FVSYSID["stabilized"][1].items():
        assert abs(doc["estimates"][name] - value) <= 2 * crb, name
    out = tmp_path / "plain.json"
    p = _run(csv, "--model", "unstable_short_period", "--method", "plain", "--json", out,
             cwd=tmp_path)
    assert p.returncode == 1, p.stderr
    assert "NOT a success" in p.stdout and "fit poor" in p.stdout
    doc = json.loads(out.read_text())
    assert doc["status"] == "converged" and not doc["success"] and doc["fit_quality"] == "poor"
    assert doc["stable"] is True


@pytest.mark.real_data
def test_unstable_bad_input_one_line(attas_path, tmp_path):
    rec = attas_path / "unStabAC_sim.asc"
    err = _one_line(_run(rec, "--model", "unstable_short_period", "--method", "magic",
                         cwd=tmp_path))
    assert "--method" in err and "magic" in err and "stabilized" in err
    err = _one_line(_run(rec, "--model", "lateral", "--method", "plain", cwd=tmp_path))
    assert "--method" in err and "unstable_short_period" in err
    err = _one_line(_data("unstable", tmp_path / "nope.asc", "-o", tmp_path / "u.csv",
                          cwd=tmp_path))
    assert "nope.asc" in err and "not found" in err


@pytest.mark.slow
@pytest.mark.real_data
def test_stall_kirchhoff_record_and_csv(attas_path, tmp_path):
    """The record itself (Mach = channel 31) gives FVSysID's TC27; so does the project CSV
    that `aeroderiv data attas` writes from it (its ``mach`` column is channel 31)."""
    from test_oem_stall import TC27

    rec = attas_path / "fAttas_qst01.asc"
    out = tmp_path / "rec.json"
    p = _run(rec, "--model", "stall_kirchhoff", "--json", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    assert doc["iterations"] == 7 and doc["success"]
    for name, (value, crb) in TC27.items():
        assert abs(doc["estimates"][name] - value) <= 2 * crb, name
    csv = tmp_path / "q1.csv"
    assert _data("attas", rec, "-o", csv, cwd=tmp_path).returncode == 0
    out = tmp_path / "csv.json"
    p = _run(csv, "--model", "stall_kirchhoff", "--json", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "ISA" not in p.stdout
    doc2 = json.loads(out.read_text())
    assert doc2["status"] == "converged" and doc2["success"]
    for name, (value, crb) in TC27.items():
        assert abs(doc2["estimates"][name] - value) <= 2 * crb, name


@pytest.mark.slow
def test_input_noise_bounds_in_table_json_and_markdown(attas_path, tmp_path):
    """--input-noise: the same estimates and bounds as without it, plus the bounds with the
    inputs' noise (each at least the Cramer-Rao bound) in the printed table, the JSON and oem.md;
    a bad channel or value is one line naming the option."""
    rec = attas_path / "fAttasAilRud1.asc"
    p = _run(rec, "--model", "lateral", "--input-noise", "da=1e-3,beta=1e-4", "--json",
             tmp_path / "n.json", "-o", tmp_path / "rep", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "n.json").read_text())
    assert doc["input_noise"] == {"da": 1e-3, "beta": 1e-4}
    for name, (value, crb) in TC01.items():
        assert f"{doc['estimates'][name]:.6g}" == f"{value:.6g}", name
        assert f"{doc['std_errors'][name]:.3g}" == f"{crb:.3g}", name
        assert doc["std_errors_input_noise"][name] >= doc["std_errors"][name], name
    assert doc["std_errors_input_noise"]["L_da"] > 1.05 * doc["std_errors"]["L_da"]
    assert "w. input n." in p.stdout
    assert "bound with input noise" in (tmp_path / "rep" / "oem.md").read_text()
    p = _run(rec, "--model", "lateral", "--input-noise", "estimate", "--json", tmp_path / "e.json",
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "e.json").read_text())
    assert set(doc["input_noise"]) == {"da", "dr", "beta"} and min(doc["input_noise"].values()) > 0
    assert all(doc["std_errors_input_noise"][n] >= doc["std_errors"][n] for n in TC01)
    err = _one_line(_run(rec, "--model", "lateral", "--input-noise", "dz=1e-3", cwd=tmp_path))
    assert "--input-noise" in err and "dz" in err
    err = _one_line(_run(rec, "--model", "lateral", "--input-noise", "da=-1", cwd=tmp_path))
    assert "--input-noise" in err and "da" in err


@pytest.mark.slow
@pytest.mark.real_data
def test_data_attas_csv_feeds_lateral_6dof(attas_path, tmp_path):
    """``aeroderiv data attas --paper`` writes the CG accelerations ax, ay, az and the
    accelerometer's ay_acc with the coefficients, so that ``aeroderiv oem CSV --model
    lateral_6dof`` runs on it as it is, with ay at the CG or (--ay sensor) at the accelerometer."""
    csv = tmp_path / "f.csv"
    d = _data("attas", "--paper", "--data-dir", attas_path, "-o", csv, cwd=tmp_path)
    assert d.returncode == 0, d.stderr
    assert {"ax", "ay", "az"} <= set(csv.read_text().splitlines()[0].split(","))
    p = _run(csv, "--model", "lateral_6dof", "--x0", "estimate", "--json", tmp_path / "o.json",
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "o.json").read_text())
    assert doc["status"] == "converged" and len(doc["segments"]) == 3
    assert doc["outputs"] == ["beta", "p", "r", "phi", "ay"]
    assert -1.2 < doc["estimates"]["CY_beta"] < -0.9 and -0.85 < doc["estimates"]["Cl_p"] < -0.7
    # --ay sensor: the accelerometer's signal (ay_acc, in the same CSV) with the model's pdot, rdot
    p = _run(csv, "--model", "lateral_6dof", "--x0", "estimate", "--ay", "sensor", "--json",
             tmp_path / "s.json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["status"] == "converged" and s["outputs"] == ["beta", "p", "r", "phi", "ay_acc"]
    assert s["estimates"]["CY_beta"] != doc["estimates"]["CY_beta"]
    err = _one_line(_run(csv, "--model", "lateral", "--ay", "sensor", cwd=tmp_path))
    assert "--ay" in err and "lateral_6dof" in err


@pytest.mark.slow
def test_neural_oe_beside_the_oem_on_hfb320(attas_path, tmp_path):
    """--neural-oe: the table, oem.json and oem.md carry the network's PDM beside the OEM's
    estimates, the same numbers as the library's fit_hfb320_output_error with the same settings
    (in-process: the programs are the ones the command compiled), and bad combinations are one
    line each."""
    import numpy as np

    from aeroderiv_jax import oem as O
    from aeroderiv_jax.fitting import FitConfig
    from aeroderiv_jax.neural_oem import NeuralOemConfig, fit_hfb320_output_error

    rec = attas_path / "hfb320_1_10.asc"
    out = tmp_path / "out.json"
    p = _run(rec, "--model", "hfb320_longitudinal", "--neural-oe", 3, "--neural-start-iterations",
             60, "--json", out, "-o", tmp_path / "report", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    n = doc["neural_oe"]
    assert set(n["estimates"]) == set(doc["estimates"]) == set(O.hfb320_longitudinal().params)
    assert n["method"] == "gauss-newton" and n["iterations"] == 3 and n["ok"]
    assert n["cost"] < n["start_cost"]
    assert n["oem_cost"] == pytest.approx(0.5 * np.log(doc["det_R"]), rel=1e-12)
    assert set(n["other_derivatives"]) == {"CD_q", "CD_de", "CL_q", "CL_de"}
    lib = fit_hfb320_output_error(
        O.tc04_data(rec), fit_config=FitConfig(arch="paper", seeds=1, iterations=60),
        config=NeuralOemConfig(method="gauss-newton", iterations=3, x0="data", tol=1e-6))
    for k, v in n["estimates"].items():
        assert v == pytest.approx(lib.tables["PDM"][k]["avg"], rel=1e-9, abs=1e-12), k
        assert n["start_estimates"][k] == pytest.approx(lib.tables["PDM_start"][k]["avg"],
                                                        rel=1e-9, abs=1e-12), k
        assert n["minus_oem_pct"][k] == pytest.approx(100 * (v / doc["estimates"][k] - 1), rel=1e-12)
    assert n["cost"] == pytest.approx(float(lib.result.cost[0]), rel=1e-9)
    assert "| Cm_de |" in p.stdout and "neural OE" in p.stdout
    md = (tmp_path / "report" / "oem.md").read_text()
    assert "## Neural output error" in md and "| CL_alpha |" in md.split("## Neural")[1]
    assert json.loads((tmp_path / "report" / "oem.json").read_text())["neural_oe"] == n
    assert {f.name for f in (tmp_path / "report").iterdir()} == {"oem.json", "oem.md", "segment_0.png"}
    for args, words in (
            (("--model", "lateral", "--neural-oe", 3), ("--neural-oe", "lateral", "fit --by output-error")),
            (("--model", "hfb320_longitudinal", "--neural-oe", 0), ("--neural-oe 0", ">= 1")),
            (("--model", "hfb320_longitudinal", "--neural-oe-method", "scg"), ("--neural-oe-method", "only with")),
            (("--model", "hfb320_longitudinal", "--neural-oe", 2, "--neural-start-iterations", 0),
             ("--neural-start-iterations 0",))):
        err = _one_line(_run(rec, *args, cwd=tmp_path))
        assert all(w in err for w in words), err
