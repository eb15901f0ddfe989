"""The single-cylinder misfire detector (`estimators.misfire.expansion`) on a fabricated crank
speed: a flywheel driven by the gas work p dV of synthetic cycles against a constant load."""

import numpy as np
import pytest

from estimators.misfire.expansion import (
    expansion_score,
    expansion_threshold,
    grid_times_from_edges,
    speed_drop_score,
)
from jaxengine.analysis import synthetic_cycle


THETA = np.arange(-360.0, 360.0, 1.0)
GEOM = dict(bore=0.067, stroke=0.055, conrod=0.084, compression_ratio=8.5)


def fabricated_run(misfire, *, seed=0, heat_j=250.0, rpm=3000.0, inertia=0.07):
    """Grid times [C, 720] (s) of a run whose cycle k burns nothing where `misfire[k]`."""
    rng = np.random.default_rng(seed)
    fired = synthetic_cycle(THETA, heat_j=heat_j, speed_rpm=rpm, p_ivc_pa=0.9e5, **GEOM)
    dv = np.gradient(np.asarray(fired["volume"]))
    load = np.sum((np.asarray(fired["pressure"]) - 1e5) * dv) / THETA.size  # J a step
    energy = 0.5 * inertia * (rpm * np.pi / 30.0) ** 2
    times, t = [], 0.0
    for k, mis in enumerate(misfire):
        h = 0.0 if mis else heat_j * (1.0 + 0.08 * rng.standard_normal())
        p = np.asarray(
            synthetic_cycle(THETA, heat_j=h, speed_rpm=rpm, p_ivc_pa=0.9e5, **GEOM)["pressure"]
        )
        row = np.empty(THETA.size)
        for i in range(THETA.size):
            row[i] = t
            energy += (p[i] - 1e5) * dv[i] - load
            t += np.deg2rad(1.0) / np.sqrt(2.0 * energy / inertia)
        times.append(row)
    return np.array(times)


def test_the_threshold_learnt_on_one_run_finds_the_misfires_of_another():
    train_mis = np.zeros(30, bool)
    train_mis[[7, 19]] = True
    s = expansion_score(THETA, fabricated_run(train_mis, seed=1))
    thr, facts = expansion_threshold(s[~train_mis], s[train_mis])
    assert facts["misfire_max"] < thr < facts["fired_min"]
    test_mis = np.zeros(30, bool)
    test_mis[[4, 5, 22]] = True  # two in a row
    s = expansion_score(THETA, fabricated_run(test_mis, seed=2))
    np.testing.assert_array_equal(s < thr, test_mis)


def test_a_misfire_scores_below_zero_and_a_fired_cycle_above():
    mis = np.zeros(6, bool)
    mis[3] = True
    s = expansion_score(THETA, fabricated_run(mis))
    assert s[3] < 0.0 < s[~mis].min()
    # the mean-speed drop of the misfired cycle is what the baseline reads
    assert np.argmin(speed_drop_score(THETA, fabricated_run(mis))) == 3


def test_edge_times_give_the_scores_of_the_grid_times():
    mis = np.zeros(4, bool)
    mis[1] = True
    t = fabricated_run(mis)
    ang = np.arange(-360.0, 360.0, 6.0)
    edges = t[:, ::6]
    got = grid_times_from_edges(
        edges.ravel(), np.tile(ang, 4), np.repeat(np.arange(4), ang.size), THETA
    )
    # the last cycle ends at its last edge (354 deg): its last window is not covered
    s_edges, s_grid = expansion_score(THETA, got), expansion_score(THETA, t)
    np.testing.assert_allclose(s_edges[:3], s_grid[:3], atol=2e-4)
    assert np.isnan(s_edges[3])


def test_misfires_that_do_not_lie_below_the_fired_cycles_are_refused():
    with pytest.raises(ValueError, match="above the lowest fired one"):
        expansion_threshold([0.01, 0.02], [0.015])
    with pytest.raises(ValueError, match="no finite score"):
        expansion_threshold([np.nan])
    thr, facts = expansion_threshold([0.02, 0.04, 0.06])  # fired only: halfway to zero
    assert thr == pytest.approx(0.01) and facts["n_misfire"] == 0
    # a fired cycle below zero: below it by its distance from the median
    assert expansion_threshold([-0.01, 0.03, 0.05])[0] == pytest.approx(-0.01 - 0.04)
