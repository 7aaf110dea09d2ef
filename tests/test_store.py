"""Saved models (aeroderiv_jax._store): bit-for-bit round trips, the documented file format, and a
clear AeroderivError naming the file for everything that is not a sound model file of ours."""

import dataclasses
import functools
import hashlib
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aeroderiv_jax import ATTAS, AeroderivError, Aircraft, __version__
from aeroderiv_jax._store import (
    CHANNEL_UNITS,
    FORMAT,
    FORMAT_VERSION,
    SavedModel,
    load_model,
    save_model,
)
from aeroderiv_jax.nn import Model, Scaling, fit_scaling, predict_batch

ROOT = Path(__file__).resolve().parents[1]
INPUTS = ("beta", "pstar", "rstar", "da", "dr")
OUTPUTS = ("CY", "Cl", "Cn")


@functools.lru_cache(maxsize=None)
def make_model(layout="per_output", dtype=jnp.float64, n_seeds=None, gain=1.0):
    """A small lateral model; ``n_seeds`` adds a leading seed axis to the weights."""
    rng = np.random.default_rng(7)
    X = rng.normal(size=(40, len(INPUTS))) * [0.05, 0.02, 0.01, 0.03, 0.04]
    Y = rng.normal(size=(40, len(OUTPUTS))) * [0.01, 0.002, 0.003]
    cast = lambda s: Scaling(*(jnp.asarray(v, dtype) for v in s))  # noqa: E731
    xs, ys = cast(fit_scaling(X, INPUTS)), cast(fit_scaling(Y, OUTPUTS))
    if layout == "joint":
        sizes, lead = (5, 6, 3), ()
    else:
        sizes, lead = (5, 1, 13, 1), (len(OUTPUTS),)
    if n_seeds is not None:
        lead = (n_seeds,) + lead
    # weights as init_network lays them out: stack axes, then (n_in + 1, n_out)
    params = tuple(
        jnp.asarray(rng.normal(scale=0.7, size=lead + (n_in + 1, n_out)), dtype)
        for n_in, n_out in zip(sizes[:-1], sizes[1:])
    )
    return Model(params, xs, ys, INPUTS, OUTPUTS, gain, layout), X


def assert_same_model(a: Model, b: Model):
    assert len(a.params) == len(b.params)
    for wa, wb in zip(a.params, b.params):
        assert wb.dtype == wa.dtype
        np.testing.assert_array_equal(np.asarray(wb), np.asarray(wa))
    for sa, sb in ((a.x_scaling, b.x_scaling), (a.y_scaling, b.y_scaling)):
        assert isinstance(sb, Scaling)
        for fa, fb in zip(sa, sb):
            assert fb.dtype == fa.dtype and fb.shape == fa.shape
            np.testing.assert_array_equal(np.asarray(fb), np.asarray(fa))
    assert (b.inputs, b.outputs, b.layout) == (a.inputs, a.outputs, a.layout)
    assert b.gain == a.gain and type(b.gain) is float


def members(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def header_of(path):
    return json.loads(members(path)["header"].tobytes().decode("utf-8"))


def rewrite(src, dst, *, header=None, arrays=None):
    """Re-zip a saved model with np.savez, optionally changing the header or the arrays."""
    m = members(src)
    h = json.loads(m.pop("header").tobytes())
    if header is not None:
        header(h)
    if arrays is not None:
        arrays(m)
    raw = np.frombuffer(json.dumps(h).encode(), np.uint8)
    with open(dst, "wb") as fh:
        np.savez(fh, header=raw, **m)
    return dst


# --------------------------------------------------------------------------------------------
# round trips


@pytest.mark.slow
@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32], ids=["float64", "float32"])
@pytest.mark.parametrize(
    "layout,n_seeds", [("joint", None), ("per_output", None), ("joint", 4), ("per_output", 2)]
)
def test_round_trip_is_bit_for_bit(tmp_path, dtype, layout, n_seeds):
    model, X = make_model(layout, dtype, n_seeds, gain=1.7)
    training = {
        "optimiser": "scg", "iterations": 3000, "cost": [3.1e-5, 2.9e-5], "status": "max_steps_reached",
    }
    extra = {"note": "ATTAS lateral, Table 2", "seeds": [0, 1, 2, 3]}
    path = save_model(tmp_path / "m.npz", model, aircraft=ATTAS, training=training, extra=extra)
    assert path == tmp_path / "m.npz"
    saved = load_model(path)
    assert isinstance(saved, SavedModel)
    assert_same_model(model, saved.model)
    assert saved.aircraft == ATTAS
    assert saved.training == training and saved.extra == extra
    assert saved.format_version == FORMAT_VERSION == 1
    assert saved.package_version == __version__
    assert saved.units == {n: CHANNEL_UNITS[n] for n in INPUTS + OUTPUTS}
    assert saved.units["beta"] == "rad" and saved.units["pstar"] == "1" and saved.units["Cn"] == "1"
    # the loaded model computes exactly what the saved one did (same arrays, same program)
    one = (lambda m: jax.tree_util.tree_map(lambda w: w[0], m.params)) if n_seeds else None
    a, b = model, saved.model
    if one is not None:
        a, b = a.replace(params=one(a)), b.replace(params=one(b))
    Xj = jnp.asarray(X[:5], dtype)
    run = jax.jit(predict_batch)
    np.testing.assert_array_equal(np.asarray(run(b, Xj)), np.asarray(run(a, Xj)))


def test_aircraft_and_context_round_trip(tmp_path):
    model, _ = make_model("joint")
    plane = Aircraft(mass=1200.0, S=16.2, span=11.0, cbar=1.5, Ixx=1.3e3, Iyy=1.8e3, Izz=2.7e3,
                     Ixz=0.0, name="trainer", noseboom=(3.1, 0.0, -0.2))
    assert plane.moment_ref_length is None
    saved = load_model(save_model(tmp_path / "a.npz", model, aircraft=plane))
    assert saved.aircraft == plane and saved.aircraft.lateral_ref_length == 11.0
    assert saved.training == {} and saved.extra == {}
    saved = load_model(save_model(tmp_path / "b.npz", model))
    assert saved.aircraft is None


def test_training_record_is_stored_as_json(tmp_path):
    model, _ = make_model("joint")
    training = {
        "cost": np.array([0.5, np.nan, 0.25]),
        "iterations": np.int64(500),
        "lambda": np.float32(0.75),
        "converged": np.bool_(False),
        "history": jnp.asarray([[1.0, 2.0], [3.0, np.inf]]),
    }
    saved = load_model(save_model(tmp_path / "m.npz", model, training=training))
    assert saved.training == {
        "cost": [0.5, None, 0.25],
        "iterations": 500,
        "lambda": 0.75,
        "converged": False,
        "history": [[1.0, 2.0], [3.0, None]],
    }


def test_units_can_be_added_and_unknown_channels_are_null(tmp_path):
    model, _ = make_model("joint")
    model = model.replace(inputs=("beta", "pstar", "rstar", "da", "h_dot"))
    saved = load_model(save_model(tmp_path / "m.npz", model, units={"h_dot": "m/s", "CY": "-"}))
    assert saved.units["h_dot"] == "m/s" and saved.units["CY"] == "-" and saved.units["beta"] == "rad"
    saved = load_model(save_model(tmp_path / "n.npz", model))
    assert saved.units["h_dot"] is None


# --------------------------------------------------------------------------------------------
# the documented format


def test_file_is_a_plain_npz_with_the_documented_header(tmp_path):
    model, _ = make_model("per_output", n_seeds=2)
    path = save_model(tmp_path / "m.npz", model, aircraft=ATTAS, training={"iterations": 3})
    m = members(path)  # numpy alone, no pickles
    assert m["header"].dtype == np.uint8 and m["header"].ndim == 1
    h = json.loads(m["header"].tobytes().decode("utf-8"))
    assert h["format"] == FORMAT == "aeroderiv_jax.model" and h["format_version"] == 1
    assert h["package"] == {"name": "aeroderiv_jax", "version": __version__}
    assert h["model"]["inputs"] == list(INPUTS) and h["model"]["outputs"] == list(OUTPUTS)
    assert h["model"]["layout"] == "per_output" and h["model"]["layer_sizes"] == [5, 1, 13, 1]
    assert h["model"]["stack_shape"] == [2, 3] and h["model"]["n_layers"] == 3
    assert h["aircraft"]["moment_ref_length"] == 10.75 and h["training"] == {"iterations": 3}
    want = {f"params_{k}" for k in range(3)} | {
        f"{s}_{f}" for s in ("x_scaling", "y_scaling") for f in ("lo", "hi", "norm_lo", "norm_hi")
    }
    assert set(m) - {"header"} == want == set(h["arrays"])
    for name in want:
        a = m[name]
        assert h["arrays"][name]["dtype"] == a.dtype.name and h["arrays"][name]["shape"] == list(a.shape)
        digest = hashlib.sha256(np.asarray(a, order="C").tobytes()).hexdigest()
        assert h["arrays"][name]["sha256"] == digest
    assert m["params_0"].shape == (2, 3, 6, 1)  # seed axis, output axis, then (n_in + 1, n_out)
    with zipfile.ZipFile(path) as zf:  # uncompressed members, header first
        assert zf.namelist()[0] == "header.npy"
        assert all(i.compress_type == zipfile.ZIP_STORED for i in zf.infolist())


def test_same_model_gives_the_same_bytes(tmp_path):
    model, _ = make_model("joint")
    a = save_model(tmp_path / "a.npz", model, aircraft=ATTAS).read_bytes()
    b = save_model(tmp_path / "b.npz", model, aircraft=ATTAS).read_bytes()
    assert a == b


def test_save_is_atomic(tmp_path, monkeypatch):
    model, _ = make_model("joint")
    path = save_model(tmp_path / "m.npz", model)
    before = path.read_bytes()

    def fail(fd):
        raise OSError("disk full")

    monkeypatch.setattr("aeroderiv_jax._io.os.fsync", fail)
    with pytest.raises(OSError, match="disk full"):
        save_model(path, make_model("per_output")[0])
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]  # no temporary file left


# --------------------------------------------------------------------------------------------
# files that are not sound models of ours


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(AeroderivError, match=r"nothere\.npz: model file not found"):
        load_model(tmp_path / "nothere.npz")
    with pytest.raises(AeroderivError, match="is a directory"):
        load_model(tmp_path)


def test_files_that_are_not_ours(tmp_path):
    (tmp_path / "a.json").write_text('{"format": "aeroderiv_jax.model"}')
    np.save(tmp_path / "b.npy", np.zeros(3))
    np.savez(tmp_path / "c.npz", weights=np.zeros(3))
    np.savez(tmp_path / "d.npz", header=np.frombuffer(b'{"format": "other"}', np.uint8))
    np.savez(tmp_path / "e.npz", header=np.zeros(3))
    np.savez(tmp_path / "f.npz", header=np.frombuffer(b"\xff{not json", np.uint8))
    (tmp_path / "g.npz").write_bytes(b"")
    for name, why in [
        ("a.json", "not a .npz"), ("b.npy", "not a .npz"), ("c.npz", "no header"),
        ("d.npz", "format 'other'"), ("e.npz", "no header"), ("f.npz", "corrupt model header"),
        ("g.npz", "not a .npz"),
    ]:
        with pytest.raises(AeroderivError, match=why) as e:
            load_model(tmp_path / name)
        assert str(tmp_path / name) in str(e.value)


@pytest.mark.parametrize("version", [2, 0, "1", None])
def test_other_format_versions_are_refused(tmp_path, version):
    model, _ = make_model("joint")
    src = save_model(tmp_path / "m.npz", model)
    dst = rewrite(src, tmp_path / "v.npz", header=lambda h: h.update(format_version=version))
    with pytest.raises(AeroderivError, match="format.version") as e:
        load_model(dst)
    assert str(dst) in str(e.value)
    if version == 2:
        assert "newer" in str(e.value) and "reads format version 1" in str(e.value)


def test_truncated_files(tmp_path):
    model, _ = make_model("per_output")
    data = save_model(tmp_path / "m.npz", model).read_bytes()
    for n in (2, 30, len(data) // 3, len(data) // 2, len(data) - 1):
        p = tmp_path / f"cut{n}.npz"
        p.write_bytes(data[:n])
        with pytest.raises(AeroderivError, match="truncated or corrupt") as e:
            load_model(p)
        assert str(p) in str(e.value)


def test_corrupted_bytes(tmp_path):
    model, _ = make_model("joint")
    path = save_model(tmp_path / "m.npz", model)
    data = bytearray(path.read_bytes())
    # a byte inside the stored values of the first weight matrix (ZIP CRC-32 catches it)
    w = np.asarray(model.params[0])
    i = bytes(data).find(w.tobytes()) + 5
    assert i > 5
    data[i] ^= 0xFF
    bad = tmp_path / "flip.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(AeroderivError, match="corrupt") as e:
        load_model(bad)
    assert str(bad) in str(e.value)


def test_changed_values_fail_the_checksum(tmp_path):
    model, _ = make_model("joint")
    src = save_model(tmp_path / "m.npz", model)

    def nudge(m):
        m["params_1"] = np.nextafter(m["params_1"], np.inf)  # one ulp, a valid ZIP

    dst = rewrite(src, tmp_path / "n.npz", arrays=nudge)
    with pytest.raises(AeroderivError, match="params_1 does not match its checksum"):
        load_model(dst)


@pytest.mark.parametrize(
    "edit,why",
    [
        (lambda h, m: [m.pop("params_1"), h["arrays"].pop("params_1")], "expected 2 weight matrices"),
        (lambda h, m: h["model"].update(layer_sizes=[5, 7, 3]), "layer_sizes"),
        (lambda h, m: h["model"].update(inputs=["beta", "pstar"]), "inputs"),
        (lambda h, m: h["model"].update(layout="stacked"), "layout"),
        (lambda h, m: h["model"].update(gain=-1.0), "gain"),
        (lambda h, m: h["model"].pop("outputs"), "model.outputs"),
        (lambda h, m: m.pop("y_scaling_hi"), "missing entries"),
        (lambda h, m: h.pop("training"), "training"),
        (lambda h, m: h.update(aircraft={"mass": 1.0}), "aircraft"),
        (lambda h, m: h["arrays"]["params_0"].update(dtype="float32"), "params_0"),
    ],
)
def test_inconsistent_contents(tmp_path, edit, why):
    model, _ = make_model("joint")
    src = save_model(tmp_path / "m.npz", model, aircraft=ATTAS)
    m = members(src)
    h = json.loads(m.pop("header").tobytes())
    edit(h, m)
    dst = tmp_path / "bad.npz"
    with open(dst, "wb") as fh:
        np.savez(fh, header=np.frombuffer(json.dumps(h).encode(), np.uint8), **m)
    with pytest.raises(AeroderivError, match=why) as e:
        load_model(dst)
    assert str(dst) in str(e.value)


def test_save_refuses_unusable_models(tmp_path):
    model, _ = make_model("joint")
    p = tmp_path / "m.npz"
    with pytest.raises(AeroderivError, match="inputs is empty"):
        save_model(p, model.replace(inputs=()))
    with pytest.raises(AeroderivError, match="network has 5 inputs, model names 3"):
        save_model(p, model.replace(inputs=("beta", "pstar", "rstar")))
    with pytest.raises(AeroderivError, match="joint network has 3 outputs"):
        save_model(p, model.replace(outputs=("CY", "Cl")))
    with pytest.raises(AeroderivError, match="per_output"):
        save_model(p, model.replace(layout="per_output"))
    with pytest.raises(AeroderivError, match="repeats"):
        save_model(p, model.replace(outputs=("CY", "Cl", "CY")))
    with pytest.raises(AeroderivError, match="expected an aeroderiv_jax Model"):
        save_model(p, model.params)
    with pytest.raises(AeroderivError, match="aircraft must be an Aircraft"):
        save_model(p, model, aircraft=dataclasses.asdict(ATTAS))
    with pytest.raises(AeroderivError, match="training must be a dict"):
        save_model(p, model, training=[1, 2])
    with pytest.raises(AeroderivError, match="dtype int32"):
        save_model(p, model.replace(params=tuple(w.astype(jnp.int32) for w in model.params)))
    flat = model.x_scaling._replace(hi=model.x_scaling.lo)
    with pytest.raises(AeroderivError, match="x_scaling data range"):
        save_model(p, model.replace(x_scaling=flat))
    with pytest.raises(AeroderivError, match="gain"):
        save_model(p, model.replace(gain=float("nan")))
    with pytest.raises(AeroderivError, match="matrix 1 has 5 rows"):
        save_model(p, model.replace(params=(model.params[0], model.params[1][:5])))
    assert not p.exists()


@pytest.mark.slow
def test_float64_model_without_x64_is_an_error_not_a_silent_rounding(tmp_path):
    """A fresh interpreter with JAX's default 32-bit mode (the config is never switched here)."""
    m64 = save_model(tmp_path / "m64.npz", make_model("joint", jnp.float64)[0])
    m32 = save_model(tmp_path / "m32.npz", make_model("joint", jnp.float32)[0])
    code = (
        "import sys\n"
        "from aeroderiv_jax import AeroderivError\n"
        "from aeroderiv_jax._store import load_model\n"
        "s = load_model(sys.argv[2])\n"
        "assert s.model.params[0].dtype.name == 'float32'\n"
        "try:\n"
        "    load_model(sys.argv[1])\n"
        "except AeroderivError as e:\n"
        "    print(e)\n"
        "else:\n"
        "    raise SystemExit('no error')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["JAX_PLATFORMS"] = "cpu"
    r = subprocess.run([sys.executable, "-c", code, str(m64), str(m32)], capture_output=True,
                       text=True, env=env, cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    assert str(m64) in r.stdout and "jax_enable_x64" in r.stdout
