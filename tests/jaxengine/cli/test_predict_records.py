"""`train tdnn` / `predict tdnn` on imported real records: the per-cycle file on the crank-angle
grid, the layout-mismatch errors and records whose TDC or gain was not calibrated."""

import json
from pathlib import Path

import equinox as eqx
import h5py
import numpy as np
import pytest
from measured_records import measured_dataset, save
from typer.testing import CliRunner

import jaxengine as je
from jaxengine.cli import app


def _cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _error(r, *match):
    assert r.exit_code == 1, r.output
    last = r.output.strip().splitlines()[-1]
    assert last.startswith("error: ") and all(m in last for m in match), r.output


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    d = tmp_path_factory.mktemp("records")
    a, b = save(d / "a.h5", seed=0), save(d / "b.h5", n_records=1, seed=3)
    model = d / "tdnn.eqx"
    # the speed follows the pressure 20 deg (1.1 ms) late: the network looks 16 samples ahead
    train = [
        "train",
        "tdnn",
        "--delays",
        "64",
        "--lead",
        "16",
        "--steps",
        "0",
        "--cycle-alpha",
        "1",
    ]
    r = _cli(*train, "--data", a, "--data", b, "--out", model)
    assert r.exit_code == 0, r.output
    assert "3 record(s)" in r.output  # both files, every record's one stretch
    on_mean = d / "tdnn_mean.eqx"
    r = _cli(*train, "--data", a, "--out", on_mean, "--reference", "mean")
    assert r.exit_code == 0, r.output
    return d, a, b, model, on_mean


def test_predict_writes_every_cycle_on_the_crank_angle_grid(records, tmp_path):
    d, a, b, model, _ = records
    out = tmp_path / "pred.h5"
    r = _cli("predict", "tdnn", "--model", model, "--data", a, "--data", b, "--out", out)
    assert r.exit_code == 0, r.output
    ds = je.io.load(a)
    with h5py.File(out) as f:
        th = f["crank_angle_deg"][...]
        true, pred = f["pressure_true"][...], f["pressure_pred"][...]
        valid = f["cycle_valid"][...].astype(bool)
        reason = f["invalid_reason"][...]
        rec = f["record"][...]
        names = json.loads(f.attrs["records"])
        keys = [str(k) for k in f.keys()]
        per_cycle = {
            k: f[k][...] for k in keys if k.endswith(("_true", "_pred")) and f[k].ndim == 1
        }
        assert f["pmax_true"].attrs["unit"] == "Pa" and f.attrs["unit_true"] == "Pa"
    np.testing.assert_array_equal(th, np.asarray(ds.result.crank_angle_deg)[0])
    assert true.shape == pred.shape == (36, th.size) and len(names) == 3
    assert rec.tolist() == [0] * 12 + [1] * 12 + [2] * 12 and "run1.txt" in names[1]
    np.testing.assert_array_equal(true[:12], np.asarray(ds.result.pressure)[0, :, 0])
    assert set(per_cycle) == {
        f"{k}_{s}" for k in ("pmax", "pmax_deg", "imep", "mfb50") for s in ("true", "pred")
    }
    assert all(v.shape == (36,) for v in per_cycle.values())
    # the first cycle of each record precedes the network's delay window: no estimate
    assert not valid[[0, 12, 24]].any() and (reason[[0, 12, 24]] == 3).all()
    assert valid.sum() >= 27
    # the labels of the measured trace, against the trace itself
    np.testing.assert_allclose(per_cycle["pmax_true"], true.max(axis=1), rtol=2e-3)
    vol = np.asarray(ds.result.volume)[0, 0]
    work = np.sum(0.5 * (true[:, 1:] + true[:, :-1]) * np.diff(vol), axis=1)
    np.testing.assert_allclose(per_cycle["imep_true"], work / np.ptp(vol), rtol=0.02)
    # the speed tells the pressure: the estimate follows the measured cycles
    t, p = true[valid], pred[valid]
    assert 1.0 - np.sum((t - p) ** 2) / np.sum((t - t.mean()) ** 2) > 0.99
    err = lambda k: np.median(np.abs(per_cycle[f"{k}_pred"] - per_cycle[f"{k}_true"])[valid])
    assert err("pmax") < 1e5 and err("pmax_deg") < 1.0 and err("mfb50") < 1.0


def test_a_model_refuses_another_recording_rate_wheel_and_grid(records, tmp_path):
    d, _, _, model, on_mean = records
    out = tmp_path / "p.h5"
    slow = save(tmp_path / "slow.h5", rate_hz=50e3)
    r = _cli("predict", "tdnn", "--model", model, "--data", slow, "--out", out)
    _error(r, "recording_rate_hz 100000", "has recording_rate_hz 50000", str(model))
    other = save(tmp_path / "36-1.h5", wheel=(36, 1))
    r = _cli("predict", "tdnn", "--model", model, "--data", other, "--out", out)
    _error(r, "trained for wheel 60-2", "has wheel 36-1")
    fine = save(tmp_path / "fine.h5", step_deg=0.5)
    r = _cli("predict", "tdnn", "--model", on_mean, "--data", fine, "--out", out)
    _error(r, "crank_step_deg 1", "has crank_step_deg 0.5")
    # a model without a reference cycle reads any grid, a model with one on its own grid
    assert _cli("predict", "tdnn", "--model", model, "--data", fine, "--out", out).exit_code == 0
    r = _cli(
        "predict", "tdnn", "--model", on_mean, "--data", d / "a.h5", "--out", out, "--overwrite"
    )
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        valid = f["cycle_valid"][...].astype(bool)
        err = {
            k: np.abs(f[f"{k}_pred"][...] - f[f"{k}_true"][...])[valid] for k in ("pmax", "imep")
        }
        deg = np.abs(f["pmax_deg_pred"][...] - f["pmax_deg_true"][...])[valid]
        scale = {k: np.median(np.abs(f[f"{k}_true"][...][valid])) for k in ("pmax", "imep")}
    # the network gives the deviation (here a tenth of the cycle at most): the training records'
    # mean cycle is added back on the right crank angles
    assert all(np.median(err[k]) < 0.1 * scale[k] for k in err) and np.median(deg) < 3.0
    r = _cli("train", "tdnn", "--data", d / "a.h5", "--data", slow, "--out", tmp_path / "m.eqx")
    _error(r, "recording_rate_hz", str(slow))


def test_a_model_on_the_map_adds_the_reference_records_mean_cycle(records, tmp_path):
    d, a, b, model, on_mean = records
    on_map = tmp_path / "tdnn_map.eqx"
    train = ["train", "tdnn", "--delays", "64", "--lead", "16", "--steps", "0"]
    r = _cli(*train, "--cycle-alpha", "1", "--data", a, "--data", b, "--out", on_map,
             "--reference", "map")  # fmt: skip
    assert r.exit_code == 0, r.output
    out = tmp_path / "p.h5"
    r = _cli("predict", "tdnn", "--model", on_map, "--data", b, "--out", out)
    _error(r, "--reference", "operating point")
    r = _cli("predict", "tdnn", "--model", model, "--data", b, "--reference", a, "--out", out)
    _error(r, "--reference", "learnt the pressure itself")
    r = _cli("predict", "tdnn", "--model", on_map, "--data", b, "--reference", b, "--out", out)
    assert r.exit_code == 0 and "B1, the reference cycle alone" in r.output, r.output
    with h5py.File(out) as f:
        valid = f["cycle_valid"][...].astype(bool)
        pmax = {k: f[f"pmax_{k}"][...][valid] for k in ("true", "pred")}
    # the deviation from b's own mean cycle, added back on it: the peaks within 10 %
    assert np.median(np.abs(pmax["pred"] - pmax["true"]) / pmax["true"]) < 0.1
    # a reference on another grid is refused before predicting
    fine = save(tmp_path / "fine.h5", step_deg=0.5)
    r = _cli("predict", "tdnn", "--model", on_mean, "--data", a, "--reference", fine,
             "--out", tmp_path / "q.h5")  # fmt: skip
    _error(r, "--reference", "crank angles a cycle", "--step-deg")


def _uncalibrated(path):
    ds = measured_dataset(seed=5)
    cal = eqx.tree_at(
        lambda c: c.pressure_gain_pa_per_v, ds.sensors["calibration"], np.array([2.6e6, np.nan])
    )
    sensors = {"calibration": cal}
    je.io.save(
        path,
        je.io.Dataset(ops=ds.ops, result=ds.result, sensors=sensors, spec=ds.spec, meta=ds.meta),
    )
    return path, ds


def test_records_not_calibrated_are_refused_unless_uncalibrated(records, tmp_path):
    _, _, _, model, _ = records
    bad, ds = _uncalibrated(tmp_path / "bad.h5")
    out = tmp_path / "p.h5"
    r = _cli("predict", "tdnn", "--model", model, "--data", bad, "--out", out)
    _error(r, "record 1 (run1.txt)", "gain not calibrated", "--uncalibrated")
    assert not out.exists()
    r = _cli("train", "tdnn", "--data", bad, "--out", tmp_path / "m.eqx")
    _error(r, "record 1 (run1.txt)", "gain not calibrated")
    r = _cli("predict", "tdnn", "--model", model, "--data", bad, "--out", out, "--uncalibrated")
    assert r.exit_code == 0 and "uncalibrated" in r.output, r.output
    with h5py.File(out) as f:
        assert f.attrs["unit_true"] == "V" and f["pressure_true"].attrs["unit"] == "V"
        assert f["pmax_true"].attrs["unit"] == "V" and f["pmax_pred"].attrs["unit"] == "Pa"
        volts = np.asarray(ds.result.pressure_voltage)[:, :, 0].reshape(-1, 720)
        np.testing.assert_array_equal(f["pressure_true"][...], volts)
        assert np.isnan(f["mfb50_true"][...]).all()  # the offset is not known


def _with_a_lost_cycle(path, cycle, **kw):
    """Records whose first one lost the wheel's edges in `cycle` (NaN speed and pressure)."""
    ds = measured_dataset(**kw)
    r = ds.result
    valid, omega, p = (np.array(x) for x in (r.cycle_valid, r.omega, r.pressure))
    valid[0, cycle], omega[0, cycle], p[0, cycle] = False, np.nan, np.nan
    r = eqx.tree_at(lambda x: (x.cycle_valid, x.omega, x.pressure), r, (valid, omega, p))
    je.io.save(
        path, je.io.Dataset(ops=ds.ops, result=r, sensors=ds.sensors, spec=ds.spec, meta=ds.meta)
    )
    return path


def test_the_mfb50_sensor_on_records_from_the_speed_alone(tmp_path):
    train = _with_a_lost_cycle(tmp_path / "train.h5", 7, n_records=4, n_cycles=30, seed=10)
    test = _with_a_lost_cycle(tmp_path / "test.h5", 12, n_records=2, n_cycles=30, seed=20)
    model, out = tmp_path / "mfb50.eqx", tmp_path / "mfb50.h5"
    r = _cli("train", "lolimot", "--data", train, "--out", model, "--models", "2")
    assert r.exit_code == 0 and "warning" not in r.output, r.output
    r = _cli("predict", "lolimot", "--model", model, "--data", test, "--out", out)
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        assert f["pressure_true"].shape == (60, 720) and "pressure_pred" not in f
        valid = f["cycle_valid"][...].astype(bool)
        true, pred = f["mfb50_true"][...], f["mfb50_pred"][...]
        assert f["record"][...].tolist() == [0] * 30 + [1] * 30
        assert f["mfb50_pred_ma14"].shape == f["misfire_filtered"].shape == (60,)
        assert f["invalid_reason"][12] == 1 and np.isnan(pred[12])  # the lost cycle
    # the phasing varies by several degrees from cycle to cycle; the sensor follows it
    assert valid.sum() >= 50 and np.std(true[valid]) > 2.0
    assert np.sqrt(np.mean((pred - true)[valid] ** 2)) < 0.5
    # on the map: the reference records' mean measured MFB50 plus the per-cycle deviation
    mapped = tmp_path / "mapped.h5"
    r = _cli("predict", "lolimot", "--model", model, "--data", test, "--reference", train,
             "--out", mapped)  # fmt: skip
    assert r.exit_code == 0 and "B1" in r.output, r.output
    ref = je.io.load(train).result
    from jaxengine.cli.prediction_file import cycle_labels

    p_ref = np.asarray(ref.pressure)[:, :, 0]
    b1 = np.concatenate(
        [cycle_labels(p_ref[i], np.asarray(ref.crank_angle_deg)[i], np.asarray(ref.volume)[i, 0])[
            "mfb50"][np.asarray(ref.cycle_valid)[i]] for i in range(p_ref.shape[0])]
    )  # fmt: skip
    with h5py.File(mapped) as f:
        np.testing.assert_array_equal(f["mfb50_sensor"][...], pred)
        on_map, rec = f["mfb50_pred"][...], f["record"][...]
    for i in (0, 1):
        k = (rec == i) & np.isfinite(pred)
        expect = np.nanmean(b1) + pred[k] - pred[k].mean()
        np.testing.assert_allclose(on_map[k], expect, rtol=1e-9)
    r = _cli("predict", "lolimot", "--model", model, "--data", test, "--reference", model,
             "--out", tmp_path / "q.h5")  # fmt: skip
    _error(r, "--reference", "not imported records")
    slow = save(tmp_path / "slow.h5", rate_hz=50e3)
    r = _cli("predict", "lolimot", "--model", model, "--data", slow, "--out", tmp_path / "p.h5")
    _error(r, "recording_rate_hz 100000", "has recording_rate_hz 50000")
    bad, _ = _uncalibrated(tmp_path / "bad.h5")
    r = _cli("predict", "lolimot", "--model", model, "--data", bad, "--out", tmp_path / "p.h5")
    _error(r, "record 1 (run1.txt)", "gain not calibrated", "--uncalibrated")
    r = _cli(
        *("predict", "lolimot", "--model", model, "--data", bad, "--out", tmp_path / "p.h5"),
        "--uncalibrated",
    )
    assert r.exit_code == 0, r.output
    with h5py.File(tmp_path / "p.h5") as f:  # the speed needs no calibration, the labels do
        assert f.attrs["unit_true"] == "V" and np.isnan(f["mfb50_true"][...]).all()
        assert np.isfinite(f["mfb50_pred"][...]).sum() >= 20
    simulated = Path(__file__).resolve().parents[2] / "data" / "v0_1" / "dataset_si1cyl.h5"
    r = _cli("train", "lolimot", "--data", train, "--data", simulated, "--out", tmp_path / "m")
    _error(r, str(simulated), "train on one kind")
    r = _cli("predict", "lolimot", "--model", model, "--data", simulated, "--out", tmp_path / "p")
    _error(r, str(simulated), "not imported records")


REAL = Path(__file__).resolve().parents[4] / "shared" / "real-data" / "tue-4gb10" / "E5"


@pytest.mark.slow
def test_real_genset_records(tmp_path):
    """Six E5 full- and half-load records of the genset train, the next repeat of each state
    is predicted: the TDNN on the training mean cycle follows the measured cycles."""
    if not REAL.is_dir():
        pytest.skip(f"the genset recordings are not at {REAL}")
    from jaxengine.recording import engine_for_recording, import_recordings, records_dataset

    spec = engine_for_recording(
        cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5
    )
    names = [f"E5_{load}_load_{i}.txt.gz" for load in ("Full", "Half") for i in (1, 2, 3, 4)]
    done, errors = import_recordings([REAL / n for n in names], spec)
    assert not errors and len(done) == 8
    train, test = tmp_path / "train.h5", tmp_path / "test.h5"
    je.io.save(train, records_dataset([r for r in done if not r.path.endswith("_4.txt.gz")], spec))
    je.io.save(test, records_dataset([r for r in done if r.path.endswith("_4.txt.gz")], spec))
    model, out = tmp_path / "tdnn.eqx", tmp_path / "pred.h5"
    r = _cli(
        *("train", "tdnn", "--data", train, "--out", model, "--delays", 400, "--steps", 100),
        *("--cycle-alpha", 1, "--val-fraction", 0.2, "--reference", "mean"),
    )
    assert r.exit_code == 0, r.output
    r = _cli("predict", "tdnn", "--model", model, "--data", test, "--out", out)
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        valid = f["cycle_valid"][...].astype(bool)
        t, p = f["pressure_true"][...][valid], f["pressure_pred"][...][valid]
    assert valid.sum() >= 18
    assert 1.0 - np.sum((t - p) ** 2) / np.sum((t - t.mean()) ** 2) > 0.9
