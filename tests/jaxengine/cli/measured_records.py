"""Small imported-record datasets built directly (no import run): a single-cylinder engine whose
crank speed dips with each cycle's pressure, so a TDNN of the speed can learn the pressure."""

import numpy as np

import jaxengine as je
from jaxengine.analysis import synthetic_cycle
from jaxengine.recording import engine_for_recording


SPEC = engine_for_recording(
    cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5
)


def _record(n_cycles, rpm, step_deg, seed, gain, n_teeth, wheel=(60, 2)):
    rng = np.random.default_rng(seed)
    theta = np.arange(-360.0, 360.0, step_deg)
    g = SPEC.geometry
    geom = dict(bore=g.bore, stroke=g.stroke, conrod=g.conrod, compression_ratio=8.5)
    heats = 230.0 + 40.0 * rng.random(n_cycles)
    starts = -22.0 + 14.0 * rng.random(n_cycles)  # the combustion phasing varies cycle by cycle
    cycles = [
        synthetic_cycle(theta, heat_j=h, start_deg=s, speed_rpm=rpm, **geom)
        for h, s in zip(heats, starts, strict=True)
    ]
    p = np.stack([c["pressure"] for c in cycles])
    vol = np.asarray(cycles[0]["volume"])
    w0 = rpm * np.pi / 30.0
    # the gas torque slows the crank after TDC: speed follows the pressure a few degrees late
    omega = w0 * (1.0 - 2e-3 * (np.roll(p, 20, axis=1) - p.mean()) / p.std())
    ang = (theta[None, :] + 720.0 * np.arange(n_cycles)[:, None]).ravel()
    dt = np.deg2rad(step_deg) / omega.ravel()
    t = np.r_[0.0, np.cumsum(dt[:-1])]
    time = t.reshape(n_cycles, -1)
    # a gap wheel (60-2) on cylinder 1's axis, a tooth every pitch but the gap's
    positions, missing = wheel
    pitch = 360.0 / positions
    teeth = np.arange(ang[0], ang[-1], pitch)
    teeth = teeth[(np.round((teeth - ang[0]) / pitch) % positions) < positions - missing]
    teeth = teeth[:n_teeth]
    tooth_time = np.interp(teeth, ang, t)
    rec = je.io.MeasuredResult.empty(
        n_cycles=n_cycles, n_cyl=1, crank_angle_deg=theta, n_teeth=n_teeth
    )
    offset = 1.5
    fields = dict(
        pressure=p[:, None],
        pressure_voltage=(p / gain + offset)[:, None],
        omega=omega,
        volume=vol[None],
        time=time - time[:, :1],
        cycle_start_s=time[:, 0],
        cycle_duration_s=np.full(n_cycles, 120.0 / rpm),
        mean_speed_rpm=np.full(n_cycles, rpm),
        cycle_valid=np.ones(n_cycles, bool),
        tooth_time_s=np.r_[tooth_time, np.full(n_teeth - tooth_time.size, np.nan)],
        tooth_angle_deg=np.r_[teeth, np.full(n_teeth - teeth.size, np.nan)],
    )
    base = {k: getattr(rec, k) for k in rec.__dataclass_fields__}
    rec = je.io.MeasuredResult(**{**base, **fields})
    cal = je.io.PressureCalibration.unknown(n_cycles)
    cal = je.io.PressureCalibration(
        **{
            **{k: getattr(cal, k) for k in cal.__dataclass_fields__},
            "tdc_angle_deg": np.float64(81.3),
            "pressure_gain_pa_per_v": np.float64(gain),
            "pressure_offset_v": np.full(n_cycles, offset),
        }
    )
    return rec, cal


def measured_dataset(
    n_records=2,
    n_cycles=12,
    rpm=3000.0,
    step_deg=1.0,
    rate_hz=100e3,
    seed=0,
    gain=2.6e6,
    wheel=(60, 2),
):
    """A `je.io.Dataset` of `n_records` imported records (each `n_cycles` cycles)."""
    n_teeth = int(n_cycles * 2 * wheel[0] + 8)
    items = [
        _record(n_cycles, rpm, step_deg, seed + i, gain, n_teeth, wheel) for i in range(n_records)
    ]
    stack = lambda cls, xs: cls(
        **{k: np.stack([getattr(x, k) for x in xs]) for k in cls.__dataclass_fields__}
    )
    result = stack(je.io.MeasuredResult, [r for r, _ in items])
    cal = stack(je.io.PressureCalibration, [c for _, c in items])
    ops = je.OperatingPoint(speed_rpm=np.full(n_records, rpm))
    meta = {
        "seed": -1,
        "engine": SPEC.name,
        "source": "recorded",
        "records": [{"name": f"run{i}.txt", "rate_hz": rate_hz} for i in range(n_records)],
    }
    return je.io.Dataset(ops=ops, result=result, sensors={"calibration": cal}, spec=SPEC, meta=meta)


def save(path, **kw):
    je.io.save(path, measured_dataset(**kw))
    return path
