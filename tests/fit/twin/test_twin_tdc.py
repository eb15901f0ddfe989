"""The TDC shift per mounting and the held-out laws in burn angles, against known answers."""

import numpy as np
import pytest

from fit.twin import shift_angle, tdc_groups
from fit.twin.holdout import burn_angles, predict_laws, wiebe_of_burn_angles


def test_shift_angle_moves_a_peak_later_and_wraps():
    th = np.arange(-360.0, 360.0, 1.0)
    p = np.exp(-(((th - 10.0) / 15.0) ** 2))
    out = np.asarray(shift_angle(p, 4.0))
    assert th[np.argmax(out)] == 14.0  # the value at theta is the input's at theta - shift
    half = np.asarray(shift_angle(p, 0.5))
    assert np.allclose(half, 0.5 * (p + np.roll(p, 1)))  # linear between the grid points
    edge = np.exp(-(((th - 355.0) / 5.0) ** 2)) + np.exp(-(((th + 365.0) / 5.0) ** 2))
    assert th[np.argmax(np.asarray(shift_angle(edge, 10.0)))] == -355.0  # round the cycle
    rows = np.asarray(shift_angle(np.stack([p, p]), np.array([[2.0], [-3.0]])))
    assert list(th[np.argmax(rows, -1)]) == [12.0, 7.0]


def test_tdc_groups_per_folder_engine_none():
    names = ["/d/E5/a.gz", "/d/E10/b.gz", "/d/E5/c.gz"]
    group, labels = tdc_groups(names)
    assert list(group) == [0, 1, 0] and labels == ("E5", "E10")
    assert list(tdc_groups(names, "engine")[0]) == [0, 0, 0]
    none, lab = tdc_groups(names, "none")
    assert list(none) == [-1, -1, -1] and lab == ()
    with pytest.raises(ValueError, match="tdc_shift"):
        tdc_groups(names, "per-file")


def test_burn_angles_invert_and_predict_between_laws():
    laws = np.array([[-20.0, 60.0, 2.0], [-45.0, 90.0, 5.5], [-8.0, 170.0, 0.9]])
    a = burn_angles(laws)
    assert np.all(np.diff(a, axis=-1) > 0)
    assert np.allclose(wiebe_of_burn_angles(a), laws, atol=1e-6)
    # the 50 % angle of a law with m = 2: start + duration (ln 2 / 6.908)^(1/3)
    assert a[0, 1] == pytest.approx(-20.0 + 60.0 * (np.log(2.0) / 6.908) ** (1 / 3), rel=1e-9)
    own = np.c_[np.array([0.4, 0.8, 0.0]), np.array([laws[0], laws[1], [0.0, 1.0, 1.0]]), [1, 3, 0]]
    feats = np.array([[3000.0, 0.0], [2900.0, 1.0], [2950.0, 0.5]])
    out = predict_laws(own, feats, [0, 1], [2], np.zeros(3, bool))
    assert np.allclose(out[:2], own[:2])  # the fitted rows stay as they are
    assert np.allclose(burn_angles(out[2, 1:4]), 0.5 * (a[0] + a[1]))  # the mid law's angles
    assert out[2, 0] == pytest.approx(0.6) and out[2, 4] == pytest.approx(2.0)
