"""A simulated genset saved as imported records: `je.simulate` of the genset-196 preset, its
wheel edges from `je.sensors.toothed_wheel` and its pressure on the grid, in the fields of a
`je.io.MeasuredResult` (what `jaxengine import` gives of a real recording), with the labels the
simulator knows."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je


SPEC = je.presets.get("genset-196")


def simulated_runs(n_runs=2, n_cycles=6, speed_rpm=3000.0, intake_pressure_bar=0.8, seed=0):
    """`n_runs` simulated runs at one operating point (cycle-to-cycle variation on), a batch."""
    ops = je.OperatingPoint(
        speed_rpm=jnp.full(n_runs, speed_rpm),
        intake_pressure_bar=jnp.full(n_runs, intake_pressure_bar),
    )
    keys = jax.random.split(jax.random.key(seed), n_runs)
    sim = lambda o, k: je.simulate(SPEC, o, n_cycles=n_cycles, key=k, output_step_deg=1.0)
    return jax.vmap(sim)(ops, keys)


def as_record(res, i):
    """Run `i` of a simulated batch as an imported record (no entry axis)."""
    one = jax.tree.map(lambda x: np.asarray(x)[i] if np.ndim(x) else x, res)
    tt = je.sensors.toothed_wheel(one, je.sensors.ToothedWheel("60-2"))
    theta = np.asarray(res.crank_angle_deg).reshape(-1, np.shape(one.pressure)[-1])[0]
    n_cycles = int(np.shape(one.pressure)[0])
    dur = np.asarray(one.cycle_duration_s, np.float64)
    ang = np.asarray(tt.tooth_angle_deg, np.float64) + 720.0 * np.asarray(tt.tooth_cycle)
    rec = je.io.MeasuredResult.empty(
        n_cycles=n_cycles, n_cyl=1, crank_angle_deg=theta, n_teeth=ang.size
    )
    p = np.asarray(one.pressure, np.float64)
    fields = dict(
        pressure=p,
        pressure_voltage=p / 2.6e6 + 1.5,
        omega=np.asarray(one.omega, np.float64),
        volume=np.asarray(one.volume, np.float64).reshape(-1, theta.size)[:1],
        time=np.asarray(one.time, np.float64),
        cycle_start_s=np.r_[0.0, np.cumsum(dur)[:-1]],
        cycle_duration_s=dur,
        mean_speed_rpm=120.0 / dur,
        cycle_valid=np.ones(n_cycles, bool),
        tooth_time_s=np.asarray(tt.tooth_time, np.float64),
        tooth_angle_deg=ang,
        imep_pa=np.asarray(one.imep_pa, np.float64),
        pmax_pa=p.max(-1),
    )
    base = {k: getattr(rec, k) for k in rec.__dataclass_fields__}
    return je.io.MeasuredResult(**{**base, **fields})


def records_dataset(res, runs, *, calibrated=True):
    """A `je.io.Dataset` of runs `runs` of a simulated batch as imported records."""
    items = [as_record(res, i) for i in runs]
    n_cycles = int(np.shape(items[0].pressure)[0])
    stack = lambda cls, xs: cls(
        **{k: np.stack([getattr(x, k) for x in xs]) for k in cls.__dataclass_fields__}
    )
    result = stack(je.io.MeasuredResult, items)
    cal = je.io.PressureCalibration.unknown(n_cycles)
    cal = je.io.PressureCalibration(
        **{
            **{k: getattr(cal, k) for k in cal.__dataclass_fields__},
            "tdc_angle_deg": np.float64(81.3 if calibrated else np.nan),
            "pressure_gain_pa_per_v": np.float64(2.6e6),
            "pressure_offset_v": np.full(n_cycles, 1.5),
        }
    )
    cal = stack(je.io.PressureCalibration, [cal] * len(items))
    ops = je.OperatingPoint(speed_rpm=np.asarray(result.mean_speed_rpm).mean(1))
    meta = {
        "seed": -1,
        "engine": SPEC.name,
        "source": "recorded",
        "records": [{"name": f"sim{i}.txt", "rate_hz": 100e3} for i in runs],
    }
    return je.io.Dataset(ops=ops, result=result, sensors={"calibration": cal}, spec=SPEC, meta=meta)
