"""The sliding-mode observer on imported real records (`je.io.MeasuredResult`).

A record holds the decoded wheel edges (`tooth_time_s`, `tooth_angle_deg` on cylinder 1's
continuous axis, pitch errors learned by the import) and the calibrated pressure on a grid aligned
to its firing TDC. The observer reads the edges only: `record_teeth` puts them on the axis where
the record's cycle k spans [720 k - 360, 720 k + 360) deg, so the observer's cycle k is the
record's; `observe_records` runs one observer per record (a batch of records is one vmapped,
jitted run: the tooth intervals are padded to a common length, the padding predicted only and
masked out of the output). The combustion law and the intake pressure come from elsewhere (a map
of laws built on other recordings, `fit.wiebe.record_map`); `record_intake_pressure` gives the
intake pressure a calibrated design record implies.
"""

import jax
import jax.numpy as jnp
import numpy as np

from estimators.observer.batch import ObserverBatch, prepare_batch, run_batch
from estimators.observer.smo import ToothInterval
from jaxengine.physics.combustion import Wiebe
from jaxengine.reduced.rigid_crank import CALIBRATION
from jaxengine.sensors import ToothTimes


def record_teeth(result) -> ToothTimes:
    """The wheel edges of one imported record (no entry axis) as the observer reads them.

    Angles are shifted so that the record's cycle k spans [720 k - 360, 720 k + 360) deg of
    cylinder 1 (`tooth_cycle` 0; `tooth_index` 0 for every edge: the import already corrected the
    pitch).

    **Raises:** `ValueError` naming the field when the record has fewer than 3 decoded edges or no
    valid cycle.

    !!! example
        ```python
        import equinox as eqx, numpy as np, jaxengine as je
        from estimators.observer.records import record_teeth
        th = np.arange(-360.0, 360.0, 0.5)
        rec = je.io.MeasuredResult.empty(n_cycles=1, n_cyl=1, crank_angle_deg=th, n_teeth=4)
        rec = eqx.tree_at(lambda r: (r.tooth_time_s, r.tooth_angle_deg, r.cycle_start_s), rec,
                          (np.arange(4) * 1e-3, 300.0 + 6.0 * np.arange(4), np.zeros(1)))
        record_teeth(rec).tooth_angle_deg      # [-360., -354., -348., -342.]
        ```
    """
    t = np.asarray(result.tooth_time_s, np.float64).reshape(-1)
    a = np.asarray(result.tooth_angle_deg, np.float64).reshape(-1)
    ok = np.isfinite(t) & np.isfinite(a)
    t, a = t[ok], a[ok]
    if t.size < 3:
        raise ValueError(
            f"observe: the record has {t.size} decoded wheel edges (tooth_time_s); the observer "
            "needs the wheel's edges: import the recording with its wheel channel"
        )
    start = np.asarray(result.cycle_start_s, np.float64).reshape(-1)
    if not np.isfinite(start).any():
        raise ValueError("observe: the record has no cycle (cycle_start_s is all NaN)")
    k0 = int(np.flatnonzero(np.isfinite(start))[0])
    a0 = float(np.interp(start[k0], t, a)) - 720.0 * k0
    return ToothTimes(
        tooth_time=t,
        tooth_index=np.zeros(t.size, np.int32),
        tooth_angle_deg=a - (a0 + 360.0),
        tooth_cycle=np.zeros(t.size, np.int32),
    )


def record_intake_pressure(results, spec, *, cylinder: int = 0) -> float:
    """The intake pressure (bar) calibrated records imply: the median over their valid cycles of
    the measured pressure at IVC over the observer model's IVC pressure ratio (so the model's
    compression starts where the records' does).

    `results`: a list of imported records (no entry axis); `spec`: the engine (valve timing).

    !!! example
        ```python
        import equinox as eqx, numpy as np, jaxengine as je
        from estimators.observer.records import record_intake_pressure
        th = np.arange(-360.0, 360.0, 0.5)
        rec = je.io.MeasuredResult.empty(n_cycles=1, n_cyl=1, crank_angle_deg=th, n_teeth=4)
        rec = eqx.tree_at(lambda r: (r.pressure, r.cycle_valid), rec,
                          (np.full((1, 1, th.size), 1.16e5), np.ones(1, bool)))
        record_intake_pressure([rec], je.presets.get("genset-196"))   # 1.0 bar
        ```
    """
    ivc = float(spec.valves.intake_close_deg) - 720.0
    values = []
    for r in results:
        th = np.asarray(r.crank_angle_deg, np.float64)
        p = np.asarray(r.pressure, np.float64)[:, cylinder]
        keep = np.asarray(r.cycle_valid, bool) & np.all(np.isfinite(p), axis=1)
        values += [float(np.interp(ivc, th, c)) for c in p[keep]]
    if not values:
        raise ValueError("record_intake_pressure: no valid calibrated cycle in the records")
    return float(np.median(values)) / CALIBRATION["ivc_pressure_ratio"] / 1e5


def _pad(meas: ToothInterval, n: int) -> ToothInterval:
    """`meas` padded to `n` intervals: the last period repeated, predict only."""
    k = n - meas.period_s.shape[0]
    if k <= 0:
        return meas
    fill = lambda x, v: jnp.concatenate([x, jnp.full((k,), v, x.dtype)])
    return ToothInterval(
        period_s=fill(meas.period_s, meas.period_s[-1]),
        dtheta_deg=fill(meas.dtheta_deg, jnp.median(meas.dtheta_deg)),
        valid=fill(meas.valid, False),
    )


def observe_records(
    spec, results, *, wiebe, intake_pressure_bar, offline=True, mode="boundary", cylinder=0
) -> list[np.ndarray]:
    """The observer's pressure of each imported record, from its wheel edges alone.

    **Arguments:**
    - `spec`: the engine with its crank train (a preset such as `genset-196`, or a twin from
      `jaxengine fit twin`); a spark-ignition spec.
    - `results`: imported records (no entry axis), one grid (`crank_angle_deg`) for all.
    - `wiebe`: a `je.Wiebe` with fields [n_records, n_cyl] (or broadcastable): each record's
      combustion law, e.g. `fit.wiebe.record_map.record_wiebe_map(...).at(speed, pin)`.
    - `intake_pressure_bar`: [n_records] (bar), e.g. `record_intake_pressure` of design records
      at the record's operating point.
    - `offline`: refine each cycle's law from the speed over the cycle (`refine_record`).

    **Returns:** per record, the pressure of cylinder `cylinder` [n_cycles, n_angles] (Pa) on its
    grid; NaN for a cycle the record's edges do not cover wholly.

    !!! example
        ```python
        import tempfile, numpy as np, jaxengine as je
        from jaxengine.recording import import_recordings, synthetic_recording
        from estimators.observer.records import observe_records
        spec = je.presets.get("genset-196")
        path = tempfile.mkdtemp() + "/run.txt"
        synthetic_recording(spec, path, duration_s=0.2)
        (rec,), _ = import_recordings([path], spec)
        law = je.Wiebe(start_deg=-15.0, duration_deg=50.0, m=2.0, energy_j=250.0)
        # the stages of observe_batch(...), compiled once for the batch: slow
        (p,) = observe_records(spec, [rec.result], wiebe=law, intake_pressure_bar=[0.9],
                               offline=False)
        p.shape == np.shape(rec.result.pressure)[::2]     # [n_cycles, n_angles]
        ```
    """
    n = len(results)
    grid = np.asarray(results[0].crank_angle_deg, np.float64)
    step = 720.0 / grid.size
    if not np.allclose(grid, -360.0 + step * np.arange(grid.size)):
        raise ValueError(
            "observe: the record's crank_angle_deg is not the grid [-360, 360) in equal steps; "
            "import it with jaxengine import"
        )
    speed = np.array([float(np.nanmean(np.asarray(r.mean_speed_rpm))) for r in results])
    pin = np.broadcast_to(np.asarray(intake_pressure_bar, np.float64), (n,))
    n_cycles = max(int(np.shape(r.pressure)[0]) for r in results)
    field = lambda x, i: jnp.broadcast_to(jnp.asarray(x), (n, spec.n_cylinders))[i]
    teeth, batches = [], []
    for i, r in enumerate(results):
        if not np.allclose(np.asarray(r.crank_angle_deg), grid):
            raise ValueError("observe: the records have different crank-angle grids")
        tt = record_teeth(r)
        teeth.append(tt)
        law = Wiebe(
            start_deg=field(wiebe.start_deg, i),
            duration_deg=field(wiebe.duration_deg, i),
            m=field(wiebe.m, i),
            energy_j=field(wiebe.energy_j, i),
        )
        batches.append(
            prepare_batch(
                spec,
                tt,
                speed_rpm=speed[i : i + 1],
                intake_pressure_bar=pin[i : i + 1],
                wiebe=law,
                n_cycles=n_cycles,
                n_samples=grid.size,
                mode=mode,
                offline=offline,
            )
        )
    length = max(b.meas.period_s.shape[-1] for b in batches)
    meas = [_pad(jax.tree.map(lambda x: x[0], b.meas), length) for b in batches]
    stack = lambda xs: jax.tree.map(lambda *x: jnp.concatenate(x), *xs)
    batch = ObserverBatch(
        observers=stack([b.observers for b in batches]),
        meas=jax.tree.map(lambda *x: jnp.stack(x), *meas),
        theta0_deg=jnp.concatenate([b.theta0_deg for b in batches]),
        pressure0=jnp.concatenate([b.pressure0 for b in batches]),
        n_cycles=n_cycles,
        n_samples=grid.size,
        refine_window=batches[0].refine_window,
    )
    obs = run_batch(batch)
    out = []
    for i, r in enumerate(results):
        p = np.array(obs.pressure, np.float64)[i, :, cylinder]
        a = np.asarray(teeth[i].tooth_angle_deg)
        k = np.arange(n_cycles)
        covered = (720.0 * k - 360.0 >= a[0]) & (720.0 * k + 360.0 <= a[-1])
        p[~covered] = np.nan
        out.append(p[: int(np.shape(r.pressure)[0])])
    return out


def on_the_map(observer, valid, reference, gain: float = 1.0) -> np.ndarray:
    """The map's cycle `reference` [n_angles] plus `gain` times the observer's per-cycle
    deviation from its mean over the valid, finite cycles of one record (Pa, [n_cycles,
    n_angles]); all NaN where the record has no such cycle. `deviation_gain` finds the gain
    on records whose pressure was measured.

    !!! example
        ```python
        import numpy as np
        from estimators.observer.records import on_the_map
        obs = np.array([[1.0, 2.0], [3.0, 4.0], [np.nan, 0.0]])
        on_the_map(obs, np.array([True, True, True]), np.array([10.0, 10.0])).tolist()
        # [[9.0, 9.0], [11.0, 11.0], [nan, 7.0]]
        ```
    """
    ok = np.asarray(valid, bool) & np.all(np.isfinite(observer), axis=1)
    if not ok.any():
        return np.full(np.shape(observer), np.nan)
    return np.asarray(reference)[None] + gain * (observer - observer[ok].mean(axis=0)[None])


def deviation_gain(observed, measured, valid) -> float:
    """The least-squares gain k of measured on observed per-cycle deviations, each from its
    record's mean over the cycles both have (valid, finite): k = sum(d_meas d_obs) / sum(d_obs²)
    pooled over the records. `observed`, `measured`: one [n_cycles, n_angles] array (Pa) per
    record; `valid`: one [n_cycles] mask per record. For `on_the_map` on other records.

    !!! example
        ```python
        import numpy as np
        from estimators.observer.records import deviation_gain
        rng = np.random.default_rng(0)
        meas = rng.normal(size=(20, 8))
        obs = 2.0 * meas + 0.1 * rng.normal(size=(20, 8))      # twice as large
        round(deviation_gain([obs], [meas], [np.ones(20, bool)]), 2)   # 0.5
        ```
    """
    num = den = 0.0
    for o, m, v in zip(observed, measured, valid):
        o, m = np.asarray(o, np.float64), np.asarray(m, np.float64)
        k = np.asarray(v, bool) & np.all(np.isfinite(o), 1) & np.all(np.isfinite(m), 1)
        if k.sum() < 2:
            continue
        do, dm = o[k] - o[k].mean(0), m[k] - m[k].mean(0)
        num, den = num + float(np.sum(do * dm)), den + float(np.sum(do * do))
    if den <= 0.0:
        raise ValueError("deviation_gain: no record with two valid, finite cycles")
    return num / den
