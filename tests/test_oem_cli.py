"""``aeroderiv oem`` run as a user runs it (subprocess): FVSysID's TC01, and bad input."""

import json
import subprocess
import sys

import pytest

from test_oem import TC01


def _run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "aeroderiv_jax", "oem", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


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
