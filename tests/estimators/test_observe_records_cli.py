"""`jaxengine observe` on imported records: a simulated genset saved as record datasets, the law
from a design file, the per-cycle prediction file, and the refusal of uncalibrated records."""

import json

import h5py
import numpy as np
import pytest
from simulated_records import records_dataset, simulated_runs
from typer.testing import CliRunner

import jaxengine as je
from jaxengine.cli import app


def _cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("observe_records")
    res = simulated_runs(n_runs=3, n_cycles=5, seed=4)
    paths = {}
    for name, runs, cal in (("design", [0], True), ("test", [1, 2], True), ("raw", [1], False)):
        paths[name] = d / f"{name}.h5"
        je.io.save(paths[name], records_dataset(res, runs, calibrated=cal))
    return paths


def test_observe_records_writes_the_prediction_file(files, tmp_path):
    out = tmp_path / "pred.h5"
    args = ["observe", "--data", files["test"], "--design", files["design"], "--online"]
    r = _cli(*args, "--engine", "genset-196", "--out", out)
    assert r.exit_code == 0, r.output
    truth = je.io.load(files["test"]).result
    with h5py.File(out) as f:
        assert f.attrs["format"] == "jaxengine-prediction" and f.attrs["estimator"] == "observer"
        true, pred = f["pressure_true"][...], f["pressure_pred"][...]
        valid = f["cycle_valid"][...].astype(bool)
        assert json.loads(f.attrs["records"])[1].endswith("(sim2.txt)")
        pmax_t, pmax_p = f["pmax_true"][...], f["pmax_pred"][...]
        assert {"imep_true", "imep_pred", "mfb50_true", "mfb50_pred", "pmax_deg_pred"} <= set(f)
    assert true.shape == pred.shape == (10, 720)
    np.testing.assert_array_equal(true[:5], np.asarray(truth.pressure)[0, :, 0])
    assert valid.sum() >= 6
    # the on-line observer with a law fitted on one other run: the peak within 20 % (a cycle
    # misaligned by a revolution, or a pressure in the wrong unit, misses by far more)
    err = np.abs(pmax_p - pmax_t)[valid] / pmax_t[valid]
    assert np.median(err) < 0.2, err


def test_observe_refuses_uncalibrated_records(files, tmp_path):
    out = tmp_path / "pred.h5"
    base = ["observe", "--design", files["design"], "--engine", "genset-196", "--online"]
    r = _cli(*base, "--data", files["raw"], "--out", out)
    assert r.exit_code == 1 and "TDC not calibrated" in r.output and "--uncalibrated" in r.output
    r = _cli(*base, "--data", files["raw"], "--out", out, "--uncalibrated")
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        assert f.attrs["unit_true"] == "V" and np.nanmax(f["pressure_true"][...]) < 10.0
    r = _cli(
        "observe",
        "--data",
        files["test"],
        "--design",
        files["design"],
        "--out",
        out.with_name("y.h5"),
    )
    assert r.exit_code == 1 and "--engine" in r.output, r.output
    r = _cli(
        "observe", "--data", files["test"], "--engine", "genset-196", "--out", tmp_path / "x.h5"
    )
    assert r.exit_code == 1 and "--design" in r.output, r.output


def test_observe_on_the_map_adds_the_observer_deviation_to_the_design_mean(files, tmp_path):
    base = ["observe", "--data", files["test"], "--design", files["design"], "--online"]
    outs = {ref: tmp_path / f"{ref}.h5" for ref in ("map", "none")}
    for ref, out in outs.items():
        r = _cli(*base, "--engine", "genset-196", "--reference", ref, "--out", out)
        assert r.exit_code == 0, r.output
        assert "B0" in r.output and "B1" in r.output and "skill" in r.output, r.output
    design = je.io.load(files["design"]).result
    p_design = np.asarray(design.pressure)[0, :, 0]
    b1 = p_design[np.asarray(design.cycle_valid)[0]].mean(axis=0)
    with h5py.File(outs["map"]) as f, h5py.File(outs["none"]) as g:
        assert f.attrs["reference"] == "map" and g.attrs["reference"] == "none"
        observer = g["pressure_pred"][...]
        np.testing.assert_array_equal(f["pressure_observer"][...], observer)
        on_map, rec = f["pressure_pred"][...], f["record"][...]
        valid = g["cycle_valid"][...].astype(bool)
    for i in np.unique(rec):
        # per record: the design mean plus the observer's deviation from its own record mean
        ok = (rec == i) & valid
        dev = observer[rec == i] - observer[ok].mean(axis=0)
        np.testing.assert_allclose(on_map[rec == i], b1[None] + dev, rtol=1e-12, atol=1e-6)
    r = _cli(*base, "--engine", "genset-196", "--reference", "mean", "--out", tmp_path / "x.h5")
    assert r.exit_code == 1 and "--reference mean" in r.output, r.output
