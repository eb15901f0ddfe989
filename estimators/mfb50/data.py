"""What the MFB50 sensor is trained and scored on: captured speed, misfire flags, bench labels.

From a batch of simulation results (a `SimResult` or a dataset's `result` with a leading
operating-point axis): the speed the sensor sees (the free-end optical encoder or the flywheel's
60-2 wheel, captured by a timer and turned into a 1 deg grid by `crank_speed`), the shared misfire
filter on it, and the bench-style label: Rassweiler-Whitrow MFB50 of the pressure as an indicating
system records it (`je.sensors.PressureTransducer`: noise and a per-cycle offset) after
polytropic pegging.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je
from estimators.mfb50.sensor import SENSORS
from estimators.mfb50.torque import crank_speed
from estimators.misfire.calibrate import misfire_excess
from estimators.misfire.segment_time import segment_time_misfire


BENCH_TRANSDUCER = dict(noise_pa=2.0e3, offset_pa=0.5e5, offset_std_pa=0.2e5)
"""The indicating transducer of the labels: 2 kPa noise, a 0.5 bar offset drawn 0.2 bar apart per
cycle (a piezo reads changes only, so the labels need pegging)."""


def _fill_ends(omega):
    """Nearest-value fill of NaNs at the record's ends (the first and last edges)."""
    w = np.array(omega, dtype=np.float64)
    flat = w.reshape(-1, w.shape[-2] * w.shape[-1])
    for row in flat:
        ok = np.isfinite(row)
        if not ok.any():
            continue
        idx = np.nonzero(ok)[0]
        row[: idx[0]] = row[idx[0]]
        row[idx[-1] + 1 :] = row[idx[-1]]
        bad = ~np.isfinite(row)
        if bad.any():  # interior gaps: linear
            row[bad] = np.interp(np.nonzero(bad)[0], idx, row[idx])
    return flat.reshape(w.shape)


def measured_speed(
    res,
    spec,
    sensor: str = "wheel",
    *,
    timer_hz: float | None = None,
    tooth_times=None,
    misfire_min_threshold: float = 0.0,
    excess: bool = False,
):
    """Captured speed [B, C, 720] (rad/s, 1 deg grid of cylinder 1's axis) and misfire flags
    [B, C, n_cyl] of a batch of results.

    `sensor="encoder"`: 1 deg lines on `spec.crank.encoder_mass` (the paper's free-end optical
    encoder), an 80 MHz counter by default; `"wheel"`: the flywheel's 60-2 wheel, a 1 MHz ECU
    timer by default, or the dataset's stored `tooth_times` (`ds.sensors["wheel"]`).
    `misfire_min_threshold`: the misfire filter's floor (`MFB50Sensor.misfire_min_threshold`);
    `excess=True` also returns each event's excess over its median (`misfire_excess`).

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je, estimators
        spec = je.presets.get("dmb-i4")
        ops = je.OperatingPoint(speed_rpm=jnp.array([1500.0, 3000.0]))
        keys = jax.random.split(jax.random.key(0), 2)
        batch = jax.vmap(lambda o, k: je.simulate(spec, o, n_cycles=2, key=k))(ops, keys)
        omega, misfire = estimators.measured_speed(batch, spec, "encoder")  # [2, 2, 720], [2, 2, 4]
        ```
    """
    if sensor not in SENSORS:
        raise ValueError(f"sensor={sensor!r}: use one of {SENSORS}")
    n_cycles = int(np.shape(res.omega)[-2])
    floor = misfire_min_threshold
    if sensor == "encoder":
        if getattr(res, "encoder_angle_deg", None) is None:
            raise ValueError(
                "the result holds no encoder_angle_deg/encoder_omega; store them "
                "(jaxengine simulate without --fields) for sensor='encoder'"
            )
        swapped = eqx.tree_at(
            lambda r: (r.sensor_angle_deg, r.omega), res, (res.encoder_angle_deg, res.encoder_omega)
        )
        et = je.sensors.encoder_times(
            swapped, resolution_deg=1.0, timer_hz=80e6 if timer_hz is None else timer_hz
        )
        angle = et.encoder_angle_deg + 720.0 * et.encoder_cycle
        omega = _fill_ends(crank_speed(et.encoder_time, angle, n_cycles=n_cycles))
        return _detected(omega, jnp.asarray(omega), spec, floor, excess)
    tt = tooth_times
    if tt is None:
        tt = je.sensors.toothed_wheel(
            res, je.sensors.ToothedWheel("60-2"), timer_hz=1e6 if timer_hz is None else timer_hz
        )
    angle = np.asarray(tt.tooth_angle_deg) + 720.0 * np.asarray(tt.tooth_cycle)
    if angle.ndim > 1:
        angle = angle.reshape(-1, angle.shape[-1])[0]
        first = lambda a: np.asarray(a).reshape(-1, angle.size)[0]
        tt = je.sensors.ToothTimes(
            tooth_time=tt.tooth_time,
            tooth_index=first(tt.tooth_index),
            tooth_angle_deg=first(tt.tooth_angle_deg),
            tooth_cycle=first(tt.tooth_cycle),
        )
    omega = _fill_ends(crank_speed(tt.tooth_time, angle, n_cycles=n_cycles))
    return _detected(omega, tt, spec, floor, excess)


def _detected(omega, signal, spec, floor, excess):
    misfire = np.asarray(segment_time_misfire(signal, spec, min_threshold=floor).misfire)
    if not excess:
        return omega, misfire
    return omega, misfire, misfire_excess(signal, spec)


def bench_mfb50(
    res,
    *,
    key,
    transducer: je.sensors.PressureTransducer | None = None,
    polytropic_index: float = 1.32,
):
    """Rassweiler-Whitrow MFB50 [B, C, n_cyl] (deg) of the transducer-recorded, polytropically
    pegged pressure of a batch of results (NaN where R&W finds no combustion)."""
    tr = je.sensors.PressureTransducer(**BENCH_TRANSDUCER) if transducer is None else transducer
    pressure = jnp.asarray(res.pressure)
    b = pressure.shape[0]
    keys = jax.random.split(key, b)
    theta = np.asarray(res.crank_angle_deg).reshape(-1, pressure.shape[-1])[0]
    out = np.empty(pressure.shape[:3])
    for i in range(b):  # one operating point at a time bounds memory
        one = jax.tree_util.tree_map(lambda x: x[i], res)
        pa = je.sensors.pressure_transducer(one, tr, key=keys[i])
        vol = np.asarray(res.volume).reshape((-1,) + np.shape(res.volume)[-2:])[0]
        f = je.analysis.cycle_features(
            np.asarray(pa.values),
            vol[None],
            theta,
            peg="polytropic",
            polytropic_index=polytropic_index,
        )
        out[i] = np.asarray(f.mfb50_deg)
    return out


def dataset_arrays(
    ds,
    sensor: str = "wheel",
    *,
    timer_hz: float | None = None,
    seed: int = 0,
    misfire_min_threshold: float = 0.0,
):
    """Everything the MFB50 sensor needs from a `je.io.Dataset` (or a result batch), per point:
    `omega` [B, C, 720], `misfire` [B, C, n_cyl] (the shared filter), `label` (bench R&W
    MFB50), `truth` (the simulator's Wiebe MFB50), `intake_pressure_bar` [B], `spec`.

    The wheel case uses the dataset's stored 60-2 capture (`ds.sensors["wheel"]`) unless
    `timer_hz` asks for a new capture of the simulated motion. `misfire_true` [B, C, n_cyl]: the
    simulator's misfires (all False when the result has none), `misfire_excess` the filter's
    excess of each event (`estimators.misfire.calibrate`); `misfire_min_threshold`: see
    `measured_speed`.
    """
    res = getattr(ds, "result", ds)
    spec = getattr(ds, "spec", None)
    if spec is None:
        raise ValueError("the dataset holds no engine spec; write it with `jaxengine simulate`")
    for field in (
        "omega",
        "pressure",
        "volume",
        "crank_angle_deg",
        "mfb50_deg",
        "time",
        "sensor_angle_deg",
        "cycle_duration_s",
    ):
        if getattr(res, field, None) is None:
            raise ValueError(
                f"the dataset has no result/{field}; the MFB50 sensor needs the "
                "full result (simulate without --fields)"
            )
    stored = getattr(ds, "sensors", {}) or {}
    tooth = stored.get("wheel") if (sensor == "wheel" and timer_hz is None) else None
    omega, misfire, excess = measured_speed(  # pyright: ignore[reportAssignmentType]
        res,
        spec,
        sensor,
        timer_hz=timer_hz,
        tooth_times=tooth,
        misfire_min_threshold=misfire_min_threshold,
        excess=True,
    )
    label = bench_mfb50(res, key=jax.random.key(seed))
    ops = getattr(ds, "ops", None)
    n = omega.shape[0]  # pyright: ignore[reportGeneralTypeIssues]
    if ops is not None:
        p = np.broadcast_to(np.asarray(ops.intake_pressure_bar, np.float64), (n,))
    else:
        raise ValueError("the dataset holds no operating points (ops/intake_pressure_bar)")
    return dict(
        omega=omega,
        misfire=misfire,
        label=label,
        truth=np.asarray(res.mfb50_deg, np.float64),
        misfire_excess=excess,
        misfire_true=(
            np.zeros(np.shape(misfire), bool)
            if getattr(res, "misfire", None) is None
            else np.asarray(res.misfire, bool)
        ),
        intake_pressure_bar=p,
        spec=spec,
    )
