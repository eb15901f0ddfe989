"""Twin data for the TDNN (fit.tdnn.twin_data) and fine-tuning a pretrained TDNN."""

import types

import numpy as np
import pytest

import jaxengine as je
from fit import fit_tdnn
from fit.tdnn.fine_tune import fine_tune_tdnn
from fit.tdnn.twin_data import twin_points, twin_records, wheel_of_record


OWN = np.array([[0.9, -20.0, 50.0, 2.0, 300.0], [0.6, -15.0, 45.0, 2.5, 200.0]])
SPEED = np.array([3000.0, 2900.0])


def test_points_follow_the_spread_rule_and_the_seed():
    pts = twin_points(SPEED, OWN, 400, seed=3, speed_spread=0.03, load_spread=0.15)
    assert pts.speed_rpm.shape == (400,) and pts.own.shape == (400, 5) and len(pts) == 400
    src = pts.source
    assert set(src.tolist()) == {0, 1}  # both records spread around
    ratio = pts.speed_rpm / SPEED[src]
    assert np.all(np.abs(ratio - 1) <= 0.03) and np.ptp(ratio) > 0.05  # fills the band
    load = pts.own[:, 0] / OWN[src, 0]
    assert np.all(np.abs(load - 1) <= 0.15) and np.ptp(load) > 0.25
    np.testing.assert_allclose(pts.own[:, 4] / OWN[src, 4], load)  # one load factor: p and Q
    assert np.all(np.abs(pts.own[:, 1] - OWN[src, 1]) <= 3.0)
    np.testing.assert_array_equal(pts.own[:, 2:4], OWN[src, 2:4])  # duration, m: the record's
    again = twin_points(SPEED, OWN, 400, seed=3)
    np.testing.assert_array_equal(again.speed_rpm, pts.speed_rpm)
    other = twin_points(SPEED, OWN, 400, seed=4)
    assert not np.allclose(other.speed_rpm, pts.speed_rpm)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(own=OWN[:, :4]), "own: give"),
        (dict(own=OWN * np.nan), "finite"),
        (dict(n=0), "at least one point"),
        (dict(load_spread=1.5), "load_spread"),
    ],
)
def test_points_refuse_bad_input(kw, match):
    args = dict(speed_rpm=SPEED, own=OWN, n=4) | kw
    with pytest.raises(ValueError, match=match):
        twin_points(args.pop("speed_rpm"), args.pop("own"), args.pop("n"), **args)


def test_wheel_of_a_record_gives_back_its_offset_and_pitch_errors():
    ang = je.sensors.wheel_pattern("60-2").tooth_angle_deg
    err = 0.03 * np.cos(np.arange(58.0))
    err -= err.mean()
    # a record that starts mid-revolution, on the cylinder-1 axis (tooth 0 at -84 deg)
    teeth = np.concatenate([ang[40:] - 84.0 - 360.0, ang - 84.0, ang - 84.0 + 360.0])
    teeth += np.concatenate([err[40:], err, err])
    w = wheel_of_record(types.SimpleNamespace(tooth_angle_deg=teeth))
    assert abs(float(w.offset_deg) + 84.0) < 1e-9
    np.testing.assert_allclose(np.asarray(w.pitch_error_deg), err, atol=1e-9)
    with pytest.raises(ValueError, match="no whole revolution"):
        wheel_of_record(types.SimpleNamespace(tooth_angle_deg=teeth[:30]))


def test_twin_records_run_at_the_points_and_repeat_with_the_seed():
    spec = je.presets.get("genset-196")
    pts = twin_points(SPEED[:1], OWN[:1], 2, seed=0)
    a = twin_records(spec, pts, n_cycles=4, seed=0)
    b = twin_records(spec, pts, n_cycles=4, seed=0)
    c = twin_records(spec, pts, n_cycles=4, seed=1)
    assert len(a) == 2
    for (x, y, _), (xb, yb, _), rpm in zip(a, b, pts.speed_rpm):
        assert x.shape == y.shape and x.size > 1200  # 4 cycles at 3000 rpm: 1640 samples
        np.testing.assert_array_equal(x, xb)
        np.testing.assert_array_equal(y, yb)
        assert abs(np.mean(x) / (rpm * np.pi / 30) - 1) < 0.02
        assert 15e5 < np.max(y) < 80e5 and np.min(y) < 1.5e5  # fired cycles and gas exchange
    assert not np.array_equal(a[0][0][:1000], c[0][0][:1000])  # CCV and jitter follow the seed


def test_fine_tuning_moves_a_wrong_pretrained_model_to_the_real_records():
    t = np.arange(12000) / 10240.0
    x = 300 + np.sin(2 * np.pi * 25 * t) + 0.3 * np.sin(2 * np.pi * 50 * t + 1)
    y = 1e5 * (2 + np.cos(2 * np.pi * 25 * t - 0.3))
    twin, _ = fit_tdnn([(x, 0.7 * y + 2e4)], 400, steps=0)  # the twin: 30 % low
    learn, val = [(x[:8000], y[:8000])], [(x[8000:], y[8000:])]
    model, info = fine_tune_tdnn(twin, learn, val_records=val, steps=0)
    assert info.kept == "least_squares" and info.val_r2 > 0.99
    # a pretrained model already right stays as it is
    right, _ = fit_tdnn([(x, y)], 400, steps=0)
    _, info = fine_tune_tdnn(right, learn, val_records=val, ridge=(1e3,), steps=0)
    assert info.val_r2 > 0.99
