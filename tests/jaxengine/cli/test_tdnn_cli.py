"""`jaxengine train tdnn` / `predict tdnn` on small record files, and the input pipeline."""

import h5py
import jax
import numpy as np
import pytest
from typer.testing import CliRunner

import estimators as es
import jaxengine as je
from jaxengine.cli import app


RATE = 10240.0


def _records(path, n=6000, rate=RATE, n_rec=2):
    t = np.arange(n) / rate
    x = np.stack(
        [
            300 + 2 * np.sin(2 * np.pi * 40 * t + i) + 0.5 * np.cos(2 * np.pi * 80 * t)
            for i in range(n_rec)
        ]
    )
    y = 3e6 + 1e6 * np.roll(x - 300, 5, axis=1)
    with h5py.File(path, "w") as f:
        f.create_dataset("speed", data=x)
        f.create_dataset("pressure", data=y)
        f.attrs["rate_hz"] = rate
    return path


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("tdnn_cli")
    data = _records(d / "train.h5")
    model = d / "tdnn.eqx"
    r = CliRunner().invoke(
        app,
        [
            "train",
            "tdnn",
            "--data",
            str(data),
            "--out",
            str(model),
            "--delays",
            "64",
            "--steps",
            "5",
        ],
    )
    assert r.exit_code == 0, r.output
    return d, data, model


def test_train_and_predict(trained):
    d, data, model = trained
    out = d / "pred.h5"
    r = CliRunner().invoke(
        app, ["predict", "tdnn", "--model", str(model), "--data", str(data), "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        yt, yp, ts = f["pressure_true"][...], f["pressure_pred"][...], f["time_s"][...]
        assert yt.shape == yp.shape == ts.shape == (2, 6000 - 63)
        np.testing.assert_allclose(np.diff(ts[0]), 1 / RATE, rtol=1e-9)
        assert np.all(f["r2"][...] > 0.999)
    assert np.max(np.abs(yp - yt)) < 0.02 * np.std(yt)


def test_cli_errors(trained, tmp_path):
    d, data, model = trained
    run = lambda *a: CliRunner().invoke(app, list(a))
    r = run(
        "predict",
        "tdnn",
        "--model",
        str(data),
        "--data",
        str(data),
        "--out",
        str(tmp_path / "p.h5"),
    )
    assert r.exit_code == 1 and "not a jaxengine model file" in r.output
    other = _records(tmp_path / "fast.h5", rate=2 * RATE)
    r = run(
        "predict",
        "tdnn",
        "--model",
        str(model),
        "--data",
        str(other),
        "--out",
        str(tmp_path / "p.h5"),
    )
    assert r.exit_code == 1 and "the model runs at 10240 Hz" in r.output
    short = _records(tmp_path / "short.h5", n=40)
    r = run(
        "predict",
        "tdnn",
        "--model",
        str(model),
        "--data",
        str(short),
        "--out",
        str(tmp_path / "p.h5"),
    )
    assert r.exit_code == 1 and "shorter than the model's delay window" in r.output
    r = run("train", "tdnn", "--data", str(data), "--out", str(model))
    assert r.exit_code == 1 and "exists" in r.output
    new = str(tmp_path / "m.eqx")
    r = run("train", "tdnn", "--data", str(data), "--out", new, "--cycle-alpha", "0.1")
    assert r.exit_code == 1 and "cannot be cycle-averaged" in r.output
    r = run("train", "tdnn", "--data", str(data), "--out", new, "--cycle-alpha", "2")
    assert r.exit_code == 1 and "--cycle-alpha must be" in r.output


def test_cycle_averaged_speed_signal_and_its_model_file(tmp_path):
    """A cycle-averaged speed: same grid as the raw one, less timing noise; the model file
    keeps the conditioning."""
    from jaxengine.sensors import synthetic_result

    res = synthetic_result(speed_rpm=1800.0, ripple=0.02, n_cycles=12)
    tt = je.sensors.toothed_wheel(res, timer_hz=1e6, jitter_s=1e-6, key=jax.random.key(0))
    exact = es.speed_signal(je.sensors.toothed_wheel(res, timer_hz=None).tooth_time)
    raw = es.speed_signal(tt.tooth_time)
    avg = es.speed_signal(tt.tooth_time, cycle_alpha=0.0)
    assert avg.start_s == raw.start_s and avg.values.shape == raw.values.shape
    n = min(raw.values.size, exact.values.size)
    tail = slice(n // 2, n)  # after six cycles of averaging
    err = lambda s: np.nanstd(np.asarray(s.values)[tail] - np.asarray(exact.values)[tail])
    assert err(avg) < 0.6 * err(raw)
    model = es.TDNN(16, cycle_alpha=0.25, key=jax.random.key(0))
    es.save_tdnn(tmp_path / "m.eqx", model)
    assert es.load_tdnn(tmp_path / "m.eqx").cycle_alpha == 0.25


def test_speed_signal_pipeline_tracks_the_true_speed():
    from jaxengine.sensors import synthetic_result

    res = synthetic_result(speed_rpm=1800.0, ripple=0.02, n_cycles=6)
    tt = je.sensors.toothed_wheel(res, timer_hz=None)
    sig = es.speed_signal(tt.tooth_time)
    assert sig.rate_hz == RATE
    assert abs(float(sig.start_s) * RATE - round(float(sig.start_s) * RATE)) < 1e-6
    true = je.sensors.resample_to_time(res, "omega", rate_hz=RATE)
    i0 = int(round(float(sig.start_s) * RATE))
    v = np.asarray(sig.values)
    ok = np.isfinite(v)
    ref = np.asarray(true.values)[i0 : i0 + v.size]
    mean = 1800.0 * np.pi / 30
    # Tooth-averaged speed, cubic between mid-tooth knots: within 0.1 % of the mean speed.
    assert np.max(np.abs(v[ok] - ref[ok])) < 1e-3 * mean
    assert np.asarray(es.decimate(np.arange(10), 5)).tolist() == [0, 5]


def _periodic_records(path, n=8000, rate=RATE):
    """Speed that says nothing (noise on 300 rad/s), pressure locked to the crank angle: the
    mean cycle (B1) predicts it, a TDNN of the speed cannot."""
    rng = np.random.default_rng(1)
    x = 300.0 + 0.2 * rng.standard_normal((2, n))
    angle = np.concatenate([np.zeros((2, 1)), np.cumsum(0.5 * (x[:, 1:] + x[:, :-1]), 1)], 1)
    y = 3e6 + 1e6 * np.cos(0.5 * angle / rate)
    with h5py.File(path, "w") as f:
        f.create_dataset("speed", data=x)
        f.create_dataset("pressure", data=y)
        f.attrs["rate_hz"] = rate
    return path


def test_train_reports_baselines_and_strict_refuses_a_model_below_b1(tmp_path):
    a, b = _records(tmp_path / "a.h5"), _records(tmp_path / "b.h5", n_rec=1)
    base = ["train", "tdnn", "--delays", "64", "--steps", "0"]
    r = CliRunner().invoke(
        app, base + ["--data", str(a), "--data", str(b), "--out", str(tmp_path / "m.eqx")]
    )
    assert r.exit_code == 0, r.output
    assert "B0" in r.output and "B1" in r.output and "warning" not in r.output
    assert "3 record(s)" in r.output  # both files read
    flat = _periodic_records(tmp_path / "p.h5")
    out = tmp_path / "p.eqx"
    r = CliRunner().invoke(app, base + ["--data", str(flat), "--out", str(out), "--strict"])
    assert r.exit_code == 1 and "does not beat B1" in r.output and not out.exists(), r.output
    r = CliRunner().invoke(app, base + ["--data", str(flat), "--out", str(out)])
    assert r.exit_code == 0 and "warning" in r.output and out.exists(), r.output
