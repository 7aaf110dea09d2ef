"""``aeroderiv data`` and ``aeroderiv eem``: files written, numbers equal to the library's,
bad input ending in one line on stderr and a non-zero exit."""

import json

import numpy as np
import pytest

from aeroderiv_jax._io import sha256_file
from aeroderiv_jax._keys import lateral_keys
from aeroderiv_jax.cli import main
from aeroderiv_jax.eem import eem, eem_table
from aeroderiv_jax.flight import PAPER_FILES, load_paper_flight, read_attas, read_csv

COLUMNS = "t alpha beta V p q r phi theta da de dr qbar pstar qstar rstar ax ay az ay_acc CX CY CZ CD CL Cl Cm Cn".split()


@pytest.fixture(scope="module")
def paper_csv(attas_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "flight.csv"
    assert main(["data", "attas", "--paper", "--data-dir", str(attas_path), "-o", str(out)]) == 0
    return out


def test_data_writes_csv_and_sidecar(paper_csv, attas_path):
    # the records' Mach number (channel 31) rides along for the models that need it
    assert paper_csv.read_text().splitlines()[0].split(",") == COLUMNS + ["mach"]
    side = json.loads(paper_csv.with_suffix(".json").read_text())
    assert side["segments"] == [0, 626, 1377] and side["n_samples"] == 2128
    assert side["moment_ref_length"] == 10.75 and side["aircraft"]["span"] == 21.5
    assert [s["sha256"] for s in side["sources"]] == [sha256_file(attas_path / f) for f in PAPER_FILES]
    f = read_csv(paper_csv)
    ref = load_paper_flight(attas_path)
    assert f.segments == ref.segments
    for c in COLUMNS[1:]:
        np.testing.assert_array_equal(f[c], ref[c], err_msg=c)  # the CSV round trip is exact
    raw = read_attas([attas_path / n for n in PAPER_FILES])
    np.testing.assert_array_equal(f["mach"], raw["mach"])
    # the accelerometer's lateral signal where it sits, less the bias the chain removed
    bias = side["preprocessing"]["biases"]["ay_acc"]
    assert bias != 0
    np.testing.assert_array_equal(f["ay_acc"], raw["ay_acc"] - bias)


def test_data_matched_chain(attas_path, tmp_path):
    out = tmp_path / "matched.csv"
    assert main(["data", "attas", "--paper", "--chain", "matched", "--data-dir", str(attas_path), "-o", str(out)]) == 0
    f = read_csv(out)
    ref = load_paper_flight(attas_path, chain="matched")
    for c in COLUMNS[1:]:
        np.testing.assert_array_equal(f[c], ref[c], err_msg=c)
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["provenance"]["config"]["chain"] == "matched"
    assert not np.array_equal(f["dr"], load_paper_flight(attas_path)["dr"])  # the controls are smoothed


@pytest.mark.slow
def test_eem_prints_and_writes_json(paper_csv, tmp_path, capsys, attas_path):
    js = tmp_path / "eem.json"
    assert main(["eem", str(paper_csv), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "l_ref = 10.75 m" in text and "Cl_p" in text and "CL_alpha" in text
    doc = json.loads(js.read_text())
    ref = eem_table(eem(load_paper_flight(attas_path)))
    for k in lateral_keys():
        assert doc["EEM"][k]["avg"] == ref["EEM"][k]["avg"]
        assert doc["EEM"][k]["rstd_pct"] == ref["EEM"][k]["rstd_pct"]
        line = next(ln for ln in text.splitlines() if ln.startswith(k + " "))
        assert float(line.split()[1]) == round(ref["EEM"][k]["avg"], 4)
    assert doc["R2"]["CY"] == ref["R2"]["CY"] and set(doc["R2"]) >= {"CY", "Cl", "Cn", "CL", "Cm"}
    assert doc["moment_ref_length"] == 10.75 and doc["bound"] == "white"
    assert "Cm_q" in doc["EEM"] and "CL_alpha" in doc["EEM"]
    assert main(["eem", str(paper_csv), "--json", str(js)]) == 2  # no overwrite without --force
    js2 = tmp_path / "col.json"
    assert main(["eem", str(paper_csv), "--colored", "--max-lag", "25", "--lateral-only", "--json", str(js2)]) == 0
    col = json.loads(js2.read_text())
    assert col["bound"] == "colored" and "CL_alpha" not in col["EEM"]
    assert col["EEM"]["Cl_p"]["rstd_pct"] > col["EEM"]["Cl_p"]["rstd_white_pct"]


def test_ailrud_asc_with_segment_row(attas_path, tmp_path, capsys):
    out = tmp_path / "ar.csv"
    rc = main(["data", "attas", "fAttasAilRud1.asc", "--segments", "752", "--data-dir", str(attas_path), "-o", str(out)])
    assert rc == 0
    assert "rows 1, 752" in capsys.readouterr().out
    assert read_csv(out).segments == (0, 751)


def _one_line_error(capsys):
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error:" in err and "Traceback" not in err
    return err


def test_data_bad_input(tmp_path, capsys, attas_path):
    out = str(tmp_path / "x.csv")
    assert main(["data", "attas", str(tmp_path / "missing.mat"), "-o", out]) == 2
    assert "missing.mat" in _one_line_error(capsys)
    assert main(["data", "attas", "--segments", "7a", "--paper", "--data-dir", str(attas_path), "-o", out]) == 2
    assert "7a" in _one_line_error(capsys)
    bad = tmp_path / "short.asc"
    np.savetxt(bad, np.zeros((20, 44)))
    assert main(["data", "attas", str(bad), "-o", out]) == 2
    assert "44 channels" in _one_line_error(capsys)
    assert main(["data", "attas", "-o", out]) == 2
    _one_line_error(capsys)
    assert main(["data", "attas", "--paper", "--data-dir", str(attas_path), "-o", str(tmp_path / "x.txt")]) == 2
    _one_line_error(capsys)


def test_eem_bad_input(tmp_path, capsys):
    deg = tmp_path / "deg.csv"
    deg.write_text("t,beta,pstar,rstar,da,dr,CY,Cl,Cn\n" + "\n".join(
        f"{0.04 * i},{5 * np.sin(i)},{0.01 * np.cos(i)},{0.01 * np.sin(2 * i)},{0.01 * np.cos(3 * i)},"
        f"{0.02 * np.sin(5 * i)},{0.1 * np.sin(i)},{0.01 * np.cos(i)},{0.01 * np.sin(i)}" for i in range(30)
    ) + "\n")
    assert main(["eem", str(deg)]) == 2
    err = _one_line_error(capsys)
    assert "deg.csv" in err and "'beta'" in err and "degrees" in err
    nop = tmp_path / "nop.csv"
    nop.write_text("t,beta,CY\n0,0.1,0.2\n0.04,0.2,0.3\n")
    assert main(["eem", str(nop)]) == 2
    assert "'pstar'" in _one_line_error(capsys)
    assert main(["eem", str(nop), "--max-lag", "5"]) == 2
    assert "--colored" in _one_line_error(capsys)
    assert main(["eem", str(tmp_path / "none.csv")]) == 2
    assert "none.csv" in _one_line_error(capsys)
