"""``aeroderiv data hfb320``: the HFB-320 record's longitudinal channels in the project CSV
vocabulary, exactly as stored (SI), with a sidecar; bad input refused in one line, outputs never
overwritten without --force."""

import json

import numpy as np
import pytest

from aeroderiv_jax.cli import main
from aeroderiv_jax.flight import read_csv, read_matrix, read_sidecar

pytestmark = pytest.mark.real_data

# column of hfb320_1_10.asc (1-based, the data README) -> channel of the project vocabulary
COLUMNS = {"t": 1, "alpha": 6, "V": 5, "q": 8, "theta": 7, "de": 2, "qbar": 3, "thrust": 4,
           "ax": 10, "az": 11, "qdot": 9}


@pytest.fixture(scope="module")
def record(attas_path):
    p = attas_path / "hfb320_1_10.asc"
    if not p.is_file():
        pytest.skip(f"{p} not found")
    return p


def _fail(capsys, *argv):
    rc = main(list(map(str, argv)))
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_channels_as_stored(record, tmp_path, capsys):
    out = tmp_path / "h.csv"
    assert main(["data", "hfb320", str(record), "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    fd = read_csv(out)
    m = read_matrix(record, 20)
    assert ["t", *fd.channels] == list(COLUMNS)
    for name, col in COLUMNS.items():
        np.testing.assert_array_equal(fd[name], m[:, col - 1], err_msg=name)  # 17 digits: exact
    assert fd.n_samples == 601 and fd.dt == pytest.approx(0.1)
    side = read_sidecar(out)
    assert side["flow_at"] == "cg" and side["columns"] == list(COLUMNS)
    assert side["sources"][0]["sha256"] and side["aircraft_name"] == "HFB-320"
    # the specific force at the CG, as the vocabulary has it: about -g in level flight
    assert -11.5 < float(np.mean(fd["az"])) < -8.5


def test_bare_name_in_data_dir(record, tmp_path, capsys):
    out = tmp_path / "h.csv"
    assert main(["data", "hfb320", record.name, "--data-dir", str(record.parent), "-o", str(out)]) == 0
    capsys.readouterr()
    assert read_csv(out).n_samples == 601


def test_bad_input_and_no_overwrite(record, attas_path, tmp_path, capsys):
    out = tmp_path / "h.csv"
    err = _fail(capsys, "data", "hfb320", attas_path / "fAttasAilRud1.asc", "-o", out)
    assert "fAttasAilRud1.asc: has 45 channels, expected 20" in err and not out.exists()
    csv = tmp_path / "x.csv"
    csv.write_text("t,a\n0,1\n")
    assert "a CSV is not an HFB-320 record" in _fail(capsys, "data", "hfb320", csv, "-o", out)
    assert "file not found" in _fail(capsys, "data", "hfb320", tmp_path / "none.asc", "-o", out)
    txt = tmp_path / "bad.asc"
    txt.write_text("0 1 x\n")
    assert "bad.asc: not a whitespace-separated numeric table" in _fail(capsys, "data", "hfb320", txt, "-o", out)
    assert "output must be a .csv" in _fail(capsys, "data", "hfb320", record, "-o", tmp_path / "h.txt")
    assert not out.exists()
    side = tmp_path / "h.json"
    side.write_text('{"mine": 1}')
    assert "exists (use --force" in _fail(capsys, "data", "hfb320", record, "-o", out)
    assert side.read_text() == '{"mine": 1}' and not out.exists()
    assert main(["data", "hfb320", str(record), "-o", str(out), "--force"]) == 0
    capsys.readouterr()
    assert json.loads(side.read_text())["n_samples"] == 601
