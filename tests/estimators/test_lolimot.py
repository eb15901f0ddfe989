"""LOLIMOT model and construction, synthetic torque, the MFB50 sensor file and CLI (issue 8)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import estimators as es
import fit
import jaxengine as je
from estimators.mfb50 import model_file


def _piecewise(n=600, seed=0):
    x = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 2))
    y = np.where(x[:, 0] > 0.0, 2.0 * x[:, 0], -x[:, 0]) + 0.5 * x[:, 1]
    return x, y


@pytest.fixture(scope="module")
def piecewise_model():
    x, y = _piecewise()
    return fit.lolimot(x, y, n_models=4, sigma=0.1)


def test_lolimot_recovers_a_piecewise_linear_function(piecewise_model):
    model, report = piecewise_model
    xt, yt = _piecewise(400, seed=1)
    err = np.asarray(model(xt)) - yt
    assert np.sqrt(np.mean(err**2)) < 0.01  # one linear model alone: 0.43
    assert report.rmse[0] > 0.3 and report.rmse[-1] < 0.005
    assert report.splits[0][1] == 0  # the kink is in input 0: the first split finds it
    assert model.n_models == 4 and model.n_inputs == 2


def test_validity_functions_normalise_to_one(piecewise_model):
    model, _ = piecewise_model
    x = np.random.default_rng(2).uniform(-3.0, 3.0, (200, 2))
    phi = np.asarray(model.validity(x))
    assert phi.shape == (200, 4)
    np.testing.assert_allclose(phi.sum(-1), 1.0, atol=1e-6)
    assert np.all(phi >= 0)


def test_out_of_region_flags():
    model, _ = fit.lolimot(*_piecewise(), n_models=4, sigma=0.33)
    x = np.array([[0.0, 0.0], [0.5, -0.5], [1.2, 0.0], [0.0, -1.1], [0.9, 0.9]])
    far = np.asarray(model.out_of_region(x))
    assert far.tolist()[:4] == [False, False, True, True]  # mapped inputs beyond +-1.05
    # far from every centre inside the box: the validity floor exp(-4.5) over the split inputs,
    # and the Mahalanobis distance to the training inputs
    log_psi = np.max(np.asarray(model.log_psi_split(x)), axis=-1)
    d2 = np.asarray(model.mahalanobis2(x))
    expect = (log_psi < -4.5) | np.any(np.abs(x) > 1.05, -1) | (d2 > 2.0 * model.train_d2_max)
    np.testing.assert_array_equal(far, expect)


def test_out_of_region_in_15_dimensions():
    """Correlated 15-D inputs (13 samples of one curve + 2 scalars): in-range cycles pass, a
    curve off the training manifold or an input beyond the box is flagged."""
    rng = np.random.default_rng(5)
    n = 1500
    a, b, s, p = rng.uniform(-1, 1, (4, n))
    t = np.linspace(-1, 1, 13)
    curves = a[:, None] * np.exp(-((t - 0.3 * b[:, None]) ** 2) / 0.2) + 0.02 * rng.normal(
        size=(n, 13)
    )
    x = np.c_[curves, s, p]
    y = 2 * b + a * s + 0.5 * p
    model, rep = fit.lolimot(x[:1000], y[:1000], n_models=4, sigma=0.24)
    assert len(model.split_inputs) < 15
    inside = np.asarray(model.out_of_region(x[1000:]))
    # the plain product over all 15 inputs would flag most of them
    all_dims = np.max(np.asarray(model.log_psi(x[1000:])), axis=-1) < -4.5
    assert inside.mean() < 0.02 and all_dims.mean() > 0.3
    odd = x[1000:1100].copy()
    odd[:, :13] = 0.5 * rng.uniform(-1, 1, (100, 13))  # no curve of the family, same range
    assert np.all(np.abs(odd) <= 1.0)
    assert np.asarray(model.out_of_region(odd)).mean() > 0.9
    big = x[1000:1010].copy()
    big[:, 14] = 1.3  # intake pressure beyond the box
    assert np.all(np.asarray(model.out_of_region(big)))


def test_bad_inputs_raise(piecewise_model):
    model, _ = piecewise_model
    with pytest.raises(ValueError, match="2 inputs"):
        model(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="NaN"):
        model(np.array([[0.0, np.nan]]))
    x, y = _piecewise(50)
    with pytest.raises(ValueError, match="finite"):
        fit.lolimot(np.where(x > 0.9, np.nan, x), y)
    with pytest.raises(ValueError, match="constant"):
        fit.lolimot(np.c_[x, np.ones(50)], y)
    with pytest.raises(ValueError, match="y must be"):
        fit.lolimot(x, y[:-1])


def test_jit_batched_and_compiled_inference_agree(piecewise_model):
    model, _ = piecewise_model
    x = jnp.asarray(_piecewise(32, seed=3)[0], model.centres.dtype)
    batched = np.asarray(jax.jit(lambda m, x: m(x))(model, x))
    looped = np.array([float(model(xi)) for xi in x])
    one = model.compiled(())
    np.testing.assert_allclose(batched, looped, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(one(x[0])), looped[0], rtol=1e-5, atol=1e-6)


def test_fine_tuning_reduces_the_loss():
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, (600, 3))
    y = x[:, 0] ** 2 + x[:, 1] * x[:, 2]
    model, rep = fit.lolimot(x[:400], y[:400], n_models=3, sigma=0.3)
    tuned, trep = fit.fine_tune_lolimot(
        model, x[:400], y[:400], val=(x[400:], y[400:]), steps=300, learning_rate=1e-2
    )
    before = np.mean((np.asarray(model(x[400:])) - y[400:]) ** 2)
    after = np.mean((np.asarray(tuned(x[400:])) - y[400:]) ** 2)
    assert after < 0.7 * before
    np.testing.assert_array_equal(np.asarray(tuned.input_low), np.asarray(model.input_low))


def test_model_file_round_trip_and_errors(tmp_path, piecewise_model):
    model, _ = piecewise_model
    spec = je.presets.get("dmb-i4")
    sensor = es.MFB50Sensor(
        model=model, spec=spec, sensor="encoder", cylinders=(0,), torque_per_bar=True
    )
    path = tmp_path / "m.eqx"
    es.save_mfb50(path, sensor, meta={"note": "test"})
    back = es.load_mfb50(path)
    assert eqx.tree_equal(back.model, model) is True or bool(eqx.tree_equal(back.model, model))
    assert back.sensor == "encoder" and back.cylinders == (0,) and back.torque_per_bar
    assert back.model.split_inputs == model.split_inputs and back.model.train_whiten is not None
    np.testing.assert_allclose(np.asarray(back.spec.crank.inertia), spec.crank.inertia)
    assert model_file.read_header(path)["meta"] == {"note": "test"}
    assert b"pickle" not in path.read_bytes()[:200]
    bad = tmp_path / "bad.eqx"
    bad.write_bytes(b"not json\n")
    with pytest.raises(ValueError, match="not a readable"):
        es.load_mfb50(bad)
    cut = tmp_path / "cut.eqx"
    cut.write_bytes(path.read_bytes()[:-20])
    with pytest.raises(ValueError, match="damaged"):
        es.load_mfb50(cut)


def test_cycle_averaged_training_samples():
    x = np.arange(2 * 5 * 1 * 2, dtype=float).reshape(2, 5, 1, 2)
    y = np.arange(10, dtype=float).reshape(2, 5, 1)
    ok = np.ones((2, 5, 1), bool)
    ok[0, 2] = False  # a filtered cycle breaks the windows that hold it
    xs, ys = fit.cycle_averaged(x, y, ok, 2)
    # point 0: windows (0,1), (3,4); point 1: (5,6), (6,7), (7,8), (8,9)
    np.testing.assert_allclose(ys, [0.5, 3.5, 5.5, 6.5, 7.5, 8.5])
    np.testing.assert_allclose(xs[:, 0], [1.0, 7.0, 11.0, 13.0, 15.0, 17.0])
    x1, y1 = fit.cycle_averaged(x, y, ok, 1)
    assert y1.size == 9
    with pytest.raises(ValueError, match="must match"):
        fit.cycle_averaged(x, y[:, :4], ok, 2)


def test_torque_per_bar_inputs():
    w = np.ones((3, 4, 13)) * 50.0
    omega = np.full((3, 720), 200.0)
    x = es.lolimot_inputs(w, omega, 0.5)
    xb = es.lolimot_inputs(w, omega, 0.5, torque_per_bar=True)
    np.testing.assert_allclose(xb[..., :13], 100.0)
    np.testing.assert_allclose(xb[..., 13:], x[..., 13:])  # speed and pressure untouched
    np.testing.assert_allclose(x[0, 0, 13], 200.0 * 30 / np.pi)
    with pytest.raises(ValueError, match="intake_pressure_bar"):
        es.lolimot_inputs(w, omega, 0.0, torque_per_bar=True)


def test_moving_average_skips_nans():
    x = np.array([1.0, 2.0, np.nan, 4.0, 5.0])
    np.testing.assert_allclose(es.moving_average_nan(x, 2), [1.0, 1.5, 2.0, 4.0, 4.5])


# --- synthetic torque on the simulator --------------------------------------------------------


@pytest.fixture(scope="module")
def stiff_run():
    """dmb-i4 with a two-mass, very stiff crank (all throws on one mass): a rigid crank."""
    spec = je.presets.get("dmb-i4")
    c = spec.crank
    two = je.CrankTrain(
        inertia=(float(c.inertia[:5].sum()), float(c.inertia[5])),
        stiffness=(2e7,),
        damping=(20.0,),
        cylinder_mass=(0, 0, 0, 0),
        load_mass=1,
        sensor_mass=1,
        encoder_mass=0,
    )
    spec = eqx.tree_at(lambda s: s.crank, spec, two)
    op = je.OperatingPoint(speed_rpm=1500.0, intake_pressure_bar=0.8, spark_advance_deg=20.0)
    res = je.simulate(spec, op, n_cycles=4, key=jax.random.key(0))
    return spec, jax.tree_util.tree_map(np.asarray, res)


def _applied_torque(spec, res):
    """sum of gas torques - friction - load on cylinder 1's axis, [C, 720] (N m)."""
    g = spec.geometry
    n = res.omega.shape[0]
    th = np.arange(-360.0, 360.0)
    _, dx, _ = je.kinematics.piston_derivatives(
        th, stroke=g.stroke, conrod=g.conrod, pin_offset=g.pin_offset
    )
    total = np.zeros((n + 2) * 720)
    for c, phi in enumerate(np.asarray(g.firing_angles_deg).astype(int)):
        torque = (res.pressure[:, c] - 1e5) * float(g.piston_area) * np.asarray(dx)
        for k in range(n):
            total[k * 720 + phi : k * 720 + phi + 720] += torque[k]
    friction = res.energy.friction_work / (4 * np.pi)
    return total[: n * 720].reshape(n, 720) - friction[:, None] - res.load_torque[:, None]


@pytest.mark.parametrize("variant", ["rigid", "flexible"])
def test_synthetic_torque_of_a_rigid_crank_is_the_applied_torque(stiff_run, variant):
    spec, res = stiff_run
    ts = es.synthetic_torque(spec, res.omega, variant=variant, cutoff_order=60.0)
    applied = _applied_torque(spec, res)
    err = (np.asarray(ts.trace) - applied)[1:-1]  # the record's first and last cycle: edges
    peak = np.max(np.abs(applied))
    assert peak > 100.0
    assert np.max(np.abs(err)) < 0.03 * peak and np.std(err) < 0.005 * peak
    assert ts.windows.shape == (4, 4, 13)
    # windows sample the trace at the firing TDCs: cylinder 1 of cycle 1 at -36..36 deg
    np.testing.assert_allclose(
        np.asarray(ts.windows[1, 0]), np.asarray(ts.trace[1, 324:397:6]), rtol=1e-9
    )


def test_synthetic_torque_errors(stiff_run):
    spec, res = stiff_run
    with pytest.raises(ValueError, match="variant"):
        es.synthetic_torque(spec, res.omega, variant="stiff")
    with pytest.raises(ValueError, match="NaN"):
        es.synthetic_torque(spec, np.where(res.omega > res.omega.mean(), np.nan, res.omega))
    with pytest.raises(ValueError, match="cycles, samples"):
        es.synthetic_torque(spec, res.omega[0])
    with pytest.raises(ValueError, match="sensor_mass"):
        es.synthetic_torque(spec, res.omega, sensor_mass=7)


def test_crank_speed_from_edges(stiff_run):
    spec, res = stiff_run
    et = je.sensors.encoder_times(res, resolution_deg=1.0, timer_hz=None)
    omega = es.crank_speed(
        et.encoder_time, et.encoder_angle_deg + 720.0 * et.encoder_cycle, n_cycles=4
    )
    ok = np.isfinite(omega)
    assert ok[1:-1].all()
    np.testing.assert_allclose(omega[ok], res.omega[ok], rtol=2e-4)


# --- the CLI on a small simulated dataset -----------------------------------------------------


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    spec = je.presets.get("dmb-i4")
    n = 6
    ops = je.OperatingPoint(
        speed_rpm=jnp.linspace(1500.0, 2500.0, n),
        intake_pressure_bar=jnp.asarray([0.5, 0.9, 0.6, 0.8, 0.7, 0.55]),
        spark_advance_deg=jnp.asarray([20.0, 26.0, 30.0, 22.0, 28.0, 24.0]),
    )
    keys = jax.random.split(jax.random.key(0), n)
    batch = jax.vmap(lambda o, k: je.simulate(spec, o, n_cycles=16, key=k))(ops, keys)
    batch = jax.tree_util.tree_map(np.asarray, batch)
    folder = tmp_path_factory.mktemp("lolimot")
    path = folder / "run.h5"
    je.io.save(
        path,
        je.io.Dataset(
            ops=jax.tree_util.tree_map(np.asarray, ops),
            result=batch,
            sensors={},
            spec=spec,
            meta={"seed": 0},
        ),
    )
    je.save_spec(spec, folder / "crank.toml")
    return folder


def test_cli_train_and_predict_lolimot(small_dataset):
    import h5py
    from typer.testing import CliRunner

    from jaxengine.cli import app

    run = CliRunner().invoke
    d = small_dataset
    args = [
        "train",
        "lolimot",
        "--data",
        str(d / "run.h5"),
        "--out",
        str(d / "m.eqx"),
        "--crank",
        str(d / "crank.toml"),
        "--models",
        "2",
        "--no-fine-tune",
    ]
    r = run(app, args)
    assert r.exit_code == 0, r.output
    assert (d / "m.eqx").exists()
    assert "validation RMSE: model" in r.output and "B1" in r.output
    assert "flagged out of region" in r.output
    r = run(app, args)  # refuses to overwrite
    assert r.exit_code == 1 and "already exists" in r.output
    r = run(
        app,
        [
            "predict",
            "lolimot",
            "--model",
            str(d / "m.eqx"),
            "--data",
            str(d / "run.h5"),
            "--out",
            str(d / "pred.h5"),
        ],
    )
    assert r.exit_code == 0, r.output
    with h5py.File(d / "pred.h5") as f:
        for name in (
            "mfb50_label",
            "mfb50_true",
            "mfb50_pred",
            "mfb50_pred_ma14",
            "mfb50_label_ma14",
            "mfb50_true_ma14",
            "misfire_filtered",
        ):
            assert f[name].shape == (6, 16, 4), name
        pred, true = f["mfb50_pred"][()], f["mfb50_true"][()]
        valid, reason = f["cycle_valid"][()], f["invalid_reason"][()]
        # every missing estimate is flagged with a reason, every flagged one is missing
        np.testing.assert_array_equal(valid == 1, np.isfinite(pred))
        assert np.all((reason == 0) == (valid == 1))
        assert set(np.unique(reason)) <= {0, 1, 2, 3}
        # in-range, normal cycles (the training points): flags at most at the stated rates
        normal = ~f["misfire_filtered"][()] & (valid == 1)
        assert f["out_of_region"][()][normal].mean() <= 0.05
        assert f["misfire_filtered"][()].mean() <= 0.01
        ok = np.isfinite(pred) & np.isfinite(true)
        assert ok.sum() > 200
        assert np.all(np.abs(pred[ok] - true[ok]) < 15.0)  # a sane estimate, not a score
        assert list(f.attrs["cylinders"]) == [1, 2, 3, 4]
    # --strict: refused (nothing written) exactly when the printed scores do not beat B1 / B0
    r = run(app, args[:-3] + ["--strict", "--out", str(d / "s.eqx"), "--data", str(d / "run.h5")])
    import re

    rm = [
        float(v)
        for v in re.findall(r"RMSE: model ([\d.]+) deg, B0 ([\d.]+) deg, B1 ([\d.]+)", r.output)[0]
    ]
    pts = re.findall(r"left-out points .* model ([\d.]+) deg, B0 ([\d.]+) deg", r.output)
    beats = rm[0] < rm[2] and all(float(a) < float(b) for a, b in pts)
    assert (r.exit_code == 0) == beats and (d / "s.eqx").exists() == beats, r.output
    r = run(app, ["train", "lolimot", "--data", str(d / "nope.h5"), "--out", str(d / "x.eqx")])
    assert r.exit_code == 1 and "no such file" in r.output
    r = run(app, args[:-3] + ["--sensor", "hall", "--overwrite"])
    assert r.exit_code == 1 and "--sensor" in r.output
