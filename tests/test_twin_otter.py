"""The NASA Twin Otter record in SIDPAC's layout: ``aeroderiv data twin-otter`` then ``aeroderiv eem
--colored morelli`` reproduce SIDPAC's equation-error estimates and both sets of bounds (its
author's stored results, ../shared/data/twin_otter/README.md) within 1%; the reader's
coefficients against the README's formulas; bad input refused in one line."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax.cli import main
from aeroderiv_jax.eem import eem
from aeroderiv_jax.flight import read_csv, read_sidecar, read_sidpac

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT.parent / "shared" / "data" / "twin_otter" / "totter_lon_020213f1_018.mat"

pytestmark = pytest.mark.real_data

# SIDPAC (twin_otter README): estimate, conventional standard error, coloured-residual one
SIDPAC = {
    "CZ": {"alpha": (-6.34893, 6.735e-3, 1.99909e-2), "qstar": (-18.4061, 0.23678, 0.552429),
           "de": (-0.626057, 6.656e-3, 1.52718e-2), "0": (-0.447963, 5.150e-5, 1.08778e-4)},
    "Cm": {"alpha": (-1.47617, 1.224e-2, 2.24184e-2), "qstar": (-36.3533, 0.43033, 0.689041),
           "de": (-1.86877, 1.210e-2, 2.03654e-2), "0": (2.30914e-3, 9.36e-5, 1.40565e-4)},
}
KEY = {"alpha": "alpha", "qstar": "q", "de": "de", "0": "0"}
RTOL = 0.01


@pytest.fixture(scope="module")
def record():
    if not RECORD.is_file():
        pytest.skip(f"Twin Otter record not found at {RECORD}")
    return RECORD


def _check(got, what):
    """got: {(coef, param): (estimate, white, coloured)}."""
    bad = []
    for coef, rows in SIDPAC.items():
        for prm, ref in rows.items():
            for g, r, name in zip(got[coef, prm], ref, ("estimate", "white std", "coloured std")):
                if not abs(g - r) <= RTOL * abs(r):
                    bad.append(f"{coef}_{prm} {name}: {g:.6g} vs SIDPAC {r:.6g}")
    assert not bad, what + ": " + "; ".join(bad)


@pytest.mark.slow
def test_library_reproduces_sidpac(record):
    fd = read_sidpac(record)
    regs = ("alpha", "qstar", "de")
    origin = {c: fd.meta["regressor_origin"][c] for c in regs}
    res = eem(fd, ("CZ", "Cm"), regs, colored="morelli", origin=origin)
    assert res.params == ("0", *regs)
    got = {(c, p): (float(res.theta[i, j]), float(res.std_error_white[i, j]), float(res.std_error[i, j]))
           for i, c in enumerate(res.outputs) for j, p in enumerate(res.params)}
    _check(got, "read_sidpac + eem")
    # the slopes and their bounds do not depend on the origin; the constants do
    plain = eem(fd, ("CZ", "Cm"), regs, colored="morelli")
    np.testing.assert_allclose(plain.theta[:, 1:], res.theta[:, 1:], rtol=1e-9)
    np.testing.assert_allclose(plain.std_error[:, 1:], res.std_error[:, 1:], rtol=1e-9)
    assert abs(float(plain.theta[1, 0]) - SIDPAC["Cm"]["0"][0]) > RTOL * abs(SIDPAC["Cm"]["0"][0])


def test_cli_reproduces_sidpac(record, tmp_path, capsys):
    out = tmp_path / "o.csv"
    assert main(["data", "twin-otter", str(record), "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    j = tmp_path / "e.json"
    rc = main(["eem", str(out), "--outputs", "CZ,Cm", "--inputs", "alpha,qstar,de", "--colored", "morelli",
               "--json", str(j)])
    text = capsys.readouterr().out
    assert rc == 0 and "morelli" in text and "constant terms at alpha" in text
    doc = json.loads(j.read_text())
    assert doc["colored"] == "morelli" and doc["bound"] == "colored"
    got = {}
    for coef, rows in SIDPAC.items():
        for prm in rows:
            e = doc["EEM"][f"{coef}_{KEY[prm]}"]
            got[coef, prm] = (e["avg"], e["std_white"], e["std"])
    _check(got, "aeroderiv data twin-otter + aeroderiv eem")


def test_channels_and_coefficients_follow_the_readme(record, tmp_path, capsys):
    from scipy.io import loadmat

    f = loadmat(str(record))["fdata"]
    c = lambda k: f[:, k - 1]  # noqa: E731 - the README's 1-based columns
    out = tmp_path / "o.csv"
    assert main(["data", "twin-otter", str(record), "-o", str(out)]) == 0
    capsys.readouterr()
    fd = read_csv(out)
    assert list(fd.channels) == "alpha beta V p q r phi theta de qbar qstar ax ay az qdot CZ Cm".split()
    g, d = 32.174, math.pi / 180
    np.testing.assert_allclose(fd["alpha"], c(4) * d, rtol=1e-15)
    np.testing.assert_allclose(fd["V"], c(2) * 0.3048, rtol=1e-15)
    np.testing.assert_allclose(fd["qstar"], c(72), rtol=1e-15)
    np.testing.assert_allclose(fd["qbar"], c(27) * 47.88025898033584, rtol=1e-12)
    np.testing.assert_allclose(fd["az"], c(13) * g * 0.3048, rtol=1e-15)
    CZ = g * c(48) * c(13) / (c(27) * c(77))
    p, r = c(5) * d, c(7) * d
    Cm = (c(50) * c(43) * d + c(52) * (p**2 - r**2) + (c(49) - c(51)) * p * r) / (c(27) * c(77) * c(79))
    np.testing.assert_allclose(fd["CZ"], CZ, rtol=1e-13)
    np.testing.assert_allclose(fd["Cm"], Cm, rtol=1e-13, atol=1e-16)
    side = read_sidecar(out)
    assert side["aircraft"]["S"] == pytest.approx(422.483473 * 0.3048**2, rel=1e-12)
    assert side["aircraft"]["cbar"] == pytest.approx(6.496063 * 0.3048, rel=1e-12)
    assert set(side["regressor_origin"]) >= {"alpha", "qstar", "de"}
    assert side["sources"][0]["sha256"]


def _variant(record, tmp_path, name, edit):
    from scipy.io import loadmat, savemat

    d = {k: v for k, v in loadmat(str(record)).items() if not k.startswith("__")}
    edit(d)
    p = tmp_path / name
    savemat(str(p), d)
    return p


def _fail(capsys, *argv):
    rc = main(list(map(str, argv)))
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_bad_input_one_line_exit_2(record, tmp_path, capsys):
    out = tmp_path / "o.csv"

    def unlabel(d):
        d["varlab"] = d["varlab"].copy()
        d["varlab"][42] = " " * 10

    def relabel(d):
        d["varlab"] = d["varlab"].copy()
        d["varlab"][3] = "* beta       (deg)"

    def no_fdata(d):
        d.pop("fdata")

    def nan(d):
        d["fdata"] = d["fdata"].copy()
        d["fdata"][7, 13] = np.nan

    cases = [
        (unlabel, "missing channel qdot (column 43"),
        (relabel, "column 4 is labelled '* beta       (deg)', expected alpha (deg)"),
        (no_fdata, "no 'fdata' matrix"),
        (nan, "channel de (column 14, elevator in deg) is not finite at row 8"),
    ]
    for i, (edit, word) in enumerate(cases):
        bad = _variant(record, tmp_path, f"bad{i}.mat", edit)
        err = _fail(capsys, "data", "twin-otter", bad, "-o", out)
        assert str(bad) in err and word in err, err
        assert not out.exists()
    text = tmp_path / "text.mat"
    text.write_text("not a MATLAB file\n")
    assert "cannot read as a MATLAB file" in _fail(capsys, "data", "twin-otter", text, "-o", out)
    assert "file not found" in _fail(capsys, "data", "twin-otter", tmp_path / "none.mat", "-o", out)
    asc = tmp_path / "rec.asc"
    asc.write_text("0 1\n1 2\n")
    assert "expected a SIDPAC .mat record" in _fail(capsys, "data", "twin-otter", asc, "-o", out)
    with pytest.raises(AeroderivError, match="no 'varlab'"):
        read_sidpac(_variant(record, tmp_path, "nolab.mat", lambda d: d.pop("varlab")))


def test_outputs_are_not_overwritten_without_force(record, tmp_path, capsys):
    out = tmp_path / "o.csv"
    side = tmp_path / "o.json"
    side.write_text('{"mine": 1}')
    err = _fail(capsys, "data", "twin-otter", record, "-o", out)
    assert f"{side}: exists (use --force to overwrite)" in err and not out.exists()
    assert side.read_text() == '{"mine": 1}'
    assert main(["data", "twin-otter", str(record), "-o", str(out), "--force"]) == 0
    capsys.readouterr()
    assert "regressor_origin" in json.loads(side.read_text())
    before = out.read_text()
    err = _fail(capsys, "data", "twin-otter", record, "-o", out)
    assert "exists (use --force" in err and out.read_text() == before
    # a bare name is looked up in --data-dir
    out2 = tmp_path / "o2.csv"
    assert main(["data", "twin-otter", record.name, "--data-dir", str(record.parent), "-o", str(out2)]) == 0
    capsys.readouterr()
    assert read_csv(out2).n_samples == 401
