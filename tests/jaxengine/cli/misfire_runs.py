"""Imported-record datasets whose crank speed is that of a flywheel driven by the gas work p dV
of synthetic cycles against a constant load, some cycles misfired (no heat), for the misfire
verbs."""

import numpy as np
from measured_records import measured_dataset

import jaxengine as je
from jaxengine.analysis import synthetic_cycle


THETA = np.arange(-360.0, 360.0, 1.0)
GEOM = dict(bore=0.067, stroke=0.055, conrod=0.084, compression_ratio=8.5)


def grid_times(misfire, *, seed=0, heat_j=250.0, rpm=3000.0, inertia=0.07):
    """When the crank passed each grid angle, [C, 720] (s, from the run's start)."""
    rng = np.random.default_rng(seed)
    fired = synthetic_cycle(THETA, heat_j=heat_j, speed_rpm=rpm, p_ivc_pa=0.9e5, **GEOM)
    dv = np.gradient(np.asarray(fired["volume"]))
    load = np.sum((np.asarray(fired["pressure"]) - 1e5) * dv) / THETA.size
    energy = 0.5 * inertia * (rpm * np.pi / 30.0) ** 2
    rows, t = [], 0.0
    for mis in misfire:
        h = 0.0 if mis else heat_j * (1.0 + 0.08 * rng.standard_normal())
        cyc = synthetic_cycle(THETA, heat_j=h, speed_rpm=rpm, p_ivc_pa=0.9e5, **GEOM)
        p = np.asarray(cyc["pressure"])
        row = np.empty(THETA.size)
        for i in range(THETA.size):
            row[i] = t
            energy += (p[i] - 1e5) * dv[i] - load
            t += np.deg2rad(1.0) / np.sqrt(2.0 * energy / inertia)
        rows.append(row)
    return np.array(rows)


def runs_dataset(patterns, *, motored=False, seed=0, invalid=(), **kw):
    """A dataset of one record per misfire pattern ([n_cycles] bool each, one length), every
    record's verdict `motored`; `invalid`: (record, cycle) pairs the import marked invalid."""
    n_cycles = len(patterns[0])
    ds = measured_dataset(n_records=len(patterns), n_cycles=n_cycles, seed=seed, **kw)
    times = np.stack([grid_times(p, seed=seed + i) for i, p in enumerate(patterns)])
    omega = np.deg2rad(1.0) / np.diff(times, axis=-1, append=np.nan)
    omega[..., -1] = omega[..., -2]
    res = ds.result
    valid = np.ones((len(patterns), n_cycles), bool)
    for r, c in invalid:
        valid[r, c] = False
    fields = {k: getattr(res, k) for k in res.__dataclass_fields__}
    fields.update(time=times - times[..., :1], omega=omega, cycle_valid=valid)
    fields["cycle_start_s"] = times[..., 0]
    meta = dict(ds.meta)
    meta["records"] = [{**r, "motored": motored} for r in meta["records"]]
    return je.io.Dataset(
        ops=ds.ops,
        result=je.io.MeasuredResult(**fields),
        sensors=ds.sensors,
        spec=ds.spec,
        meta=meta,
    )


def save_runs(path, patterns, **kw):
    je.io.save(path, runs_dataset(patterns, **kw))
    return path
