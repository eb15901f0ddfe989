"""TDNN training records from a calibrated twin (sim-to-real regimes (b) and (c), issue 15).

The twin (`fit.identify_engine`, `jaxengine fit twin`) is a spec plus, per fitted record, its
intake pressure and Wiebe law (`fit.twin.OWN`). Twin data are made in three steps:

1. `twin_points`: operating points spread around the recorded ones. Rule: each point takes
   one fitted fired record (drawn uniformly), its speed times 1 + `speed_spread` u1, its
   intake pressure and heat released times one load factor 1 + `load_spread` u2, its Wiebe
   start + `start_spread_deg` u3, with u ~ U(-1, 1); duration and form factor are the record's.
2. `twin_records`: each point simulated for `n_cycles` with the spec's cycle-to-cycle variation
   drawn per cycle about that law (`ccv_*` of `spec.combustion`, as `je.simulate` draws them
   about its correlations), the dynamometer holding the speed; its 60-2 wheel captured with
   the wheel's pitch errors and Gaussian edge jitter; then the same path as a real record
   (`estimators.tdnn.measured_input.measured_records`): tooth speed on the import's
   (pitch-corrected) tooth angles, pressure interpolated to the network's time grid.
3. `wheel_of_record`: the wheel a real record was decoded with (offset and the pitch errors
   the import learnt), so that the twin's edges fall where the real ones do.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je
from estimators.tdnn.measured_input import measured_records
from fit.twin.parameters import OWN


@dataclasses.dataclass(frozen=True)
class TwinPoints:
    """Operating points for the twin: `speed_rpm` [n] (rev/min), `own` [n, 5] (the twin's
    per-record unknowns, `fit.twin.OWN`: intake pressure bar, Wiebe start deg, duration deg,
    form factor, heat released J), `source` [n] (the record each was spread around)."""

    speed_rpm: np.ndarray
    own: np.ndarray
    source: np.ndarray

    def __len__(self) -> int:
        return int(self.speed_rpm.shape[0])


def twin_points(
    speed_rpm,
    own,
    n: int,
    *,
    seed: int = 0,
    speed_spread: float = 0.03,
    load_spread: float = 0.15,
    start_spread_deg: float = 3.0,
) -> TwinPoints:
    """`n` operating points spread around the recorded ones (the rule in the module docstring).

    `speed_rpm` [m] (rev/min) and `own` [m, 5] (`fit.twin.OWN`) of the twin's fitted fired
    records (`TwinFit.own`, or the `own` of each record in `twin.json`); `seed` makes the draw
    reproducible.

    !!! example
        ```python
        import numpy as np
        from fit.tdnn.twin_data import twin_points
        own = np.array([[0.9, -20.0, 50.0, 2.0, 300.0], [0.6, -15.0, 45.0, 2.0, 200.0]])
        pts = twin_points([3000.0, 3050.0], own, 8, seed=0)
        pts.speed_rpm.shape, pts.own.shape          # (8,), (8, 5)
        ```
    """
    speed = np.atleast_1d(np.asarray(speed_rpm, np.float64))
    own = np.atleast_2d(np.asarray(own, np.float64))
    if own.shape != (speed.shape[0], len(OWN)):
        raise ValueError(
            f"own: give [n_records={speed.shape[0]}, {len(OWN)}] values of {OWN}, "
            f"got shape {own.shape}."
        )
    if speed.size == 0 or not (np.all(np.isfinite(speed)) and np.all(np.isfinite(own))):
        raise ValueError("speed_rpm, own: give at least one record with finite values.")
    if n < 1:
        raise ValueError(f"n: give at least one point, got {n}.")
    for name, v in (("speed_spread", speed_spread), ("load_spread", load_spread)):
        if not 0.0 <= v < 1.0:
            raise ValueError(f"{name} must be in [0, 1), got {v}.")
    rng = np.random.default_rng(seed)
    src = rng.integers(0, speed.shape[0], n)
    u = rng.uniform(-1.0, 1.0, (n, 3))
    out = own[src].copy()
    load = 1.0 + load_spread * u[:, 1]
    out[:, 0] *= load
    out[:, 4] *= load
    out[:, 1] += start_spread_deg * u[:, 2]
    return TwinPoints(speed_rpm=speed[src] * (1.0 + speed_spread * u[:, 0]), own=out, source=src)


def wheel_of_record(result, pattern: str = "60-2") -> je.sensors.ToothedWheel:
    """The wheel an imported record (`je.io.MeasuredResult`) was decoded with: tooth 0's
    angle (deg, cylinder-1 axis) and each tooth's pitch error (deg, mean zero), from its
    pitch-corrected tooth angles (the first revolution after the gap).

    !!! example
        ```python
        import types, numpy as np, jaxengine as je
        from fit.tdnn.twin_data import wheel_of_record
        ang = je.sensors.wheel_pattern("60-2").tooth_angle_deg
        err = 0.02 * np.sin(np.arange(58.0))
        teeth = np.concatenate([ang + err - 90.0, ang + err + 270.0])
        w = wheel_of_record(types.SimpleNamespace(tooth_angle_deg=teeth))
        float(w.offset_deg), float(np.max(np.abs(w.pitch_error_deg - (err - err.mean()))))
        ```
    """
    p = je.sensors.wheel_pattern(pattern)
    a = np.asarray(result.tooth_angle_deg, np.float64)
    a = a[np.isfinite(a)]
    nominal = np.asarray(p.tooth_angle_deg, np.float64)
    gaps = np.flatnonzero(np.diff(a) > 1.5 * 360.0 / p.n_positions)
    if gaps.size == 0 or a.size < gaps[0] + 1 + p.n_teeth:
        raise ValueError(
            f"tooth_angle_deg: no whole revolution after the {pattern} wheel's gap; "
            "give an imported record with at least two revolutions."
        )
    rev = a[gaps[0] + 1 : gaps[0] + 1 + p.n_teeth] - nominal
    offset = float(np.mean(rev))
    return je.sensors.ToothedWheel(
        pattern, offset_deg=_wrap(offset), pitch_error_deg=jnp.asarray(rev - offset)
    )


def _wrap(angle: float) -> float:
    return float((angle + 360.0) % 720.0 - 360.0)


def _cycle_laws(spec, own, n_cycles, key):
    """Per-cycle Wiebe laws [n_cycles, 1] about one record's law, with the spec's CCV."""
    c = spec.combustion
    z = jax.random.normal(key, (4, n_cycles, 1))
    return je.Wiebe(
        start_deg=own[1] + c.ccv_start_std_deg * z[0],
        duration_deg=own[2] * jnp.exp(c.ccv_duration_cov * z[1]),
        m=own[3] * jnp.exp(c.ccv_m_cov * z[2]),
        energy_j=own[4] * (1.0 + c.ccv_energy_cov * z[3]),
    )


@eqx.filter_jit
def _simulate(spec, rpm, own, keys, n_cycles, warmup_cycles, step_deg):
    def one(rpm, own, key):
        op = je.OperatingPoint(speed_rpm=rpm, intake_pressure_bar=own[0])
        return je.simulate(
            spec,
            op,
            n_cycles=n_cycles,
            warmup_cycles=warmup_cycles,
            step_deg=step_deg,
            output_step_deg=step_deg,
            wiebe=_cycle_laws(spec, own, n_cycles, key),
            key=key,
        )

    return jax.vmap(one)(rpm, own, keys)


def simulate_points(
    spec,
    points: TwinPoints,
    *,
    n_cycles: int = 12,
    seed: int = 0,
    step_deg: float = 1.0,
    warmup_cycles: int = 2,
):
    """The twin's `je.SimResult` batch [n_points, ...] at `points`, with cycle-to-cycle
    variation drawn from `seed`; `step_deg` 1.0 and `warmup_cycles` 2 as the twin was fitted
    (`fit.twin.SimSettings`). Compiled once per spec structure, batch size and settings."""
    keys = jax.random.split(jax.random.key(seed), len(points))
    rpm = jnp.asarray(points.speed_rpm, jnp.result_type(float))
    own = jnp.asarray(points.own, jnp.result_type(float))
    return _simulate(spec, rpm, own, keys, int(n_cycles), int(warmup_cycles), float(step_deg))


def twin_records(
    spec,
    points: TwinPoints,
    *,
    n_cycles: int = 12,
    wheel: je.sensors.ToothedWheel | None = None,
    jitter_s: float = 1e-6,
    seed: int = 0,
    rate_hz: float = 10240.0,
    decimation: int = 5,
    cylinder: int = 0,
    step_deg: float = 1.0,
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """TDNN records (speed x [n] rad/s, pressure y [n] Pa, start_s) of the twin at `points`,
    through the path a real record takes (module docstring); one record per point.

    `spec`: the twin (`je.load_spec("twin.toml")`); `wheel`: the recorded wheel
    (`wheel_of_record`; default a plain 60-2); `jitter_s`: edge timing noise (s, 1-sigma);
    `seed` draws the cycle-to-cycle variation and the jitter.

    !!! example
        ```python
        import numpy as np, jaxengine as je
        from fit.tdnn.twin_data import twin_points, twin_records
        spec = je.presets.get("genset-196")
        pts = twin_points([3000.0], np.array([[0.8, -20.0, 45.0, 2.0, 250.0]]), 2)
        recs = twin_records(spec, pts, n_cycles=4)     # je.simulate(...) at each point
        [(x.shape, y.shape) for x, y, _ in recs]    # two records of ~0.15 s at 10240 Hz
        ```
    """
    wheel = je.sensors.ToothedWheel() if wheel is None else wheel
    res = simulate_points(spec, points, n_cycles=n_cycles, seed=seed, step_deg=step_deg)
    tt = je.sensors.toothed_wheel(
        res, wheel, timer_hz=None, jitter_s=jitter_s, key=jax.random.key(seed + 1)
    )
    # the import's tooth angles carry the pitch errors it learnt: the edges' true angles
    err = np.asarray(wheel.pitch_error_deg, np.float64)[np.asarray(tt.tooth_index)]
    angle = np.asarray(tt.tooth_angle_deg) + err + 720.0 * np.asarray(tt.tooth_cycle)
    out = []
    for i in range(len(points)):
        rec = _measured(res, i, np.asarray(tt.tooth_time)[i], angle)
        out += measured_records(
            rec, cylinder=cylinder, pattern=wheel.pattern.name, rate_hz=rate_hz,
            decimation=decimation, min_samples=1,
        )  # fmt: skip
    return out


def _measured(res, i, tooth_time, tooth_angle):
    """Record i of a simulated batch as the fields `measured_records` reads."""
    import types

    take = lambda a: np.asarray(a)[i]
    start = take(res.cycle_start_s)
    n_cyc = start.shape[0]
    return types.SimpleNamespace(
        tooth_time_s=tooth_time,
        tooth_angle_deg=tooth_angle,
        cycle_start_s=start,
        time=take(res.time),
        pressure=take(res.pressure),
        cycle_valid=np.ones(n_cyc, bool),
    )
