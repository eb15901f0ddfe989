"""The integration step `jaxengine simulate` picks per point (`je.maps.step_for`), checked: at
each band's slowest and fastest speed, halving its step changes peak pressure by < 0.1 %, its
angle and MFB50 by < 0.02 deg and IMEP by < 0.1 % (0.2 % in the slow band: 0.13 % at 600 rpm)
(float64, prescribed speed)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxengine as je
from jaxengine import maps
from jaxengine.cli.simulate_run import _groups


def test_step_for_bands_and_output_grid():
    np.testing.assert_array_equal(maps.step_for([600.0, 1999.0, 2000.0, 6000.0]), [0.5, 0.5, 1, 1])
    # never coarser than the output grid, always a divisor of it
    np.testing.assert_array_equal(maps.step_for([3000.0], output_step_deg=0.5), [0.5])
    np.testing.assert_array_equal(maps.step_for([3000.0, 800.0], output_step_deg=1.5), [0.75, 0.5])
    with pytest.raises(ValueError, match="output_step_deg"):
        maps.step_for([3000.0], output_step_deg=0.0)


def test_cli_groups_points_by_step():
    ops = maps.grid(speed_rpm=[800.0, 2500.0, 1200.0, 4000.0])
    groups = _groups(ops, np.arange(4), {"output_step_deg": 1.0})
    assert [(o["step_deg"], list(i)) for o, i in groups] == [(0.5, [0, 2]), (1.0, [1, 3])]
    assert _groups(ops, np.array([1, 2]), {})[0][1].tolist() == [2]  # pending points only
    given = _groups(ops, np.arange(4), {"step_deg": 0.25})
    assert len(given) == 1 and given[0][0]["step_deg"] == 0.25  # --step overrides the rule


def _mfb50_from_state(res, i):
    f = np.asarray(res.burned_fraction[i, 0, 0])
    theta = np.asarray(res.crank_angle_deg[i])
    f_res = f[int(np.argmin(np.abs(theta + 90.0)))]
    x = (f - f_res) / (1 - f_res)
    sel = (theta > -60) & (theta < 150)
    return np.interp(0.5, x[sel], theta[sel])


def _check_band(engine, speeds, imep_tol=1e-3):
    spec = je.presets.get(engine)
    steps = np.unique(maps.step_for(speeds))
    assert steps.size == 1, "the speeds must lie in one band"
    n = len(speeds)
    if spec.combustion.kind == "si":
        load = dict(intake_pressure_bar=jnp.full(n, 0.9), spark_advance_deg=jnp.full(n, 20.0))
    else:
        load = dict(fuel_mass_mg=jnp.full(n, 18.0), injection_advance_deg=jnp.full(n, 20.0))
    ops = je.OperatingPoint(speed_rpm=jnp.asarray(speeds), **load)
    out = []
    for step in (float(steps[0]), float(steps[0]) / 2):
        res = jax.vmap(
            lambda o, s=step: je.simulate(
                spec, o, n_cycles=1, key=jax.random.key(0), step_deg=s, warmup_cycles=3,
                speed_mode="prescribed",
            )
        )(ops)  # fmt: skip
        assert np.all(np.asarray(res.result) == 0)
        out.append(res)
    coarse, fine = out
    for i, speed in enumerate(speeds):
        p1, p2 = float(coarse.pmax_pa[i, 0, 0]), float(fine.pmax_pa[i, 0, 0])
        assert abs(p1 / p2 - 1) < 1e-3, (speed, p1 / p2 - 1)
        assert abs(float(coarse.pmax_deg[i, 0, 0]) - float(fine.pmax_deg[i, 0, 0])) < 0.02, speed
        assert abs(_mfb50_from_state(coarse, i) - _mfb50_from_state(fine, i)) < 0.02, speed
        i1, i2 = float(coarse.imep_pa[i, 0, 0]), float(fine.imep_pa[i, 0, 0])
        assert abs(i1 / i2 - 1) < imep_tol, (speed, i1 / i2 - 1)


def test_fast_band_converges_dmb_i4():
    lowest = maps.STEP_BANDS[0][0]
    _check_band("dmb-i4", [lowest, 6000.0])


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["si-1cyl", "changfa-186f"])
def test_fast_band_converges_other_presets(engine):
    _check_band(engine, [maps.STEP_BANDS[0][0], 6000.0])


@pytest.mark.slow
def test_slow_band_converges_dmb_i4():
    _check_band("dmb-i4", [600.0, maps.STEP_BANDS[0][0] - 500.0], imep_tol=2e-3)
