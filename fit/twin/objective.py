"""What the twin is fitted to, and the residual through `je.simulate`.

`record_targets` reduces each recording to its mean cycle on the simulator's grid: the
cylinder-1 pressure (Pa) and the tooth-resolved speed ripple (omega minus its cycle mean,
rad/s), over the valid cycles only; plus the mean speed and, for a run-down, the deceleration.
`twin_residual` simulates one record from the engine-wide and per-record unknowns and returns
the pressure error in units of the measured peak and the ripple error in units of the
measured ripple's RMS, so that the residual's RMS reads directly as the targets' "% of peak"
and "% of ripple".
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je
from fit.twin.parameters import apply_shared, to_value
from fit.twin.tdc import shift_angle


def ripple(omega):
    """The tooth-resolved speed ripple of cycles [..., S] (rad/s): omega minus its least-squares
    straight line over the cycle, so a cycle whose mean speed drifts (a governor, a run-down, a
    dynamometer correcting) keeps only the within-cycle waveform.

    !!! example
        ```python
        import numpy as np
        from fit.twin import ripple
        th = np.arange(720.0)
        r = ripple(300.0 + 0.01 * th + np.sin(np.deg2rad(2 * th)))
        float(np.max(np.abs(r - np.sin(np.deg2rad(2 * th)))))   # < 0.02
        ```
    """
    s = omega.shape[-1]
    x = jnp.linspace(-1.0, 1.0, s)
    om = jnp.asarray(omega)
    mean = jnp.mean(om, -1, keepdims=True)
    slope = jnp.sum((om - mean) * x, -1, keepdims=True) / jnp.sum(x**2)
    return om - mean - slope * x


@dataclasses.dataclass(frozen=True)
class RecordTargets:
    """Mean-cycle targets of n recordings on the simulation grid `theta` [S] (deg).

    `pressure`, `ripple` [n, S] (Pa, rad/s; NaN where not recorded); `speed_rpm`, `decel`
    (rad/s^2, the run-down's mean deceleration, NaN for fewer than 2 cycles), `motored`,
    `n_cycles` (valid cycles), `peak_pa`, `ripple_rms` [n]; `names` [n] (file or entry).
    Built by `record_targets` (see its example); `take(index)` keeps some records.
    """

    names: tuple
    theta: np.ndarray
    pressure: np.ndarray
    ripple: np.ndarray
    speed_rpm: np.ndarray
    decel: np.ndarray
    motored: np.ndarray
    n_cycles: np.ndarray
    peak_pa: np.ndarray
    ripple_rms: np.ndarray

    def take(self, index):
        """The targets of the records `index` (a list of ints)."""
        idx = np.asarray(index, int)
        out = {}
        for f in dataclasses.fields(self):
            a = getattr(self, f.name)
            out[f.name] = a if f.name == "theta" else a[idx] if isinstance(a, np.ndarray) else a
        out["names"] = tuple(self.names[i] for i in idx)
        return RecordTargets(**out)


def _entries(ds, k):
    """Per entry of one dataset: (name, motored flag or None, result arrays)."""
    res = ds.result
    p = np.asarray(res.pressure, float)
    if p.ndim == 3:  # a single result without an entry axis
        p = p[None]
    n = p.shape[0]
    lead = lambda name, nd: (
        None
        if getattr(res, name, None) is None
        else np.asarray(getattr(res, name)).reshape((n,) + np.shape(getattr(res, name))[-nd:])
    )
    omega = lead("omega", 2)
    if omega is None:
        raise ValueError(
            f"dataset {k}: the twin needs the crank speed `omega` [n_cycles, n_samples]; "
            "import the recording with its wheel channel or simulate without --fields."
        )
    valid = lead("cycle_valid", 1)
    dur = lead("cycle_duration_s", 1)
    records = (ds.meta or {}).get("records") or [{}] * n
    out = []
    for i in range(n):
        meta = records[i] if i < len(records) and isinstance(records[i], dict) else {}
        name = str(meta.get("file", f"dataset{k}[{i}]"))
        motored = meta.get("motored")
        ok = np.ones(p.shape[1], bool) if valid is None else np.asarray(valid[i], bool)
        ok &= np.all(np.isfinite(p[i, :, 0]), -1) & np.all(np.isfinite(omega[i]), -1)
        out.append((name, motored, p[i, :, 0], omega[i], None if dur is None else dur[i], ok))
    return out


def record_targets(records, *, step_deg=1.0):
    """Mean-cycle targets of every entry of one dataset or a list of datasets.

    Each entry's `pressure` (cylinder 1) and `omega` are averaged over its valid cycles
    (`cycle_valid`, finite) and put on the simulator's grid -360..360-step (deg). An entry is
    motored when `meta["records"][i]["motored"]` says so, else when the pressure 20 deg after
    TDC is below 1.1 times the pressure 20 deg before it (no heat release).

    !!! example
        ```python
        import types, numpy as np
        from fit.twin import record_targets
        th = np.arange(-360.0, 360.0, 1.0)
        v = 1e-4 * (1.1 - np.cos(np.deg2rad(th)))              # a volume-like curve
        res = types.SimpleNamespace(                            # or je.io.load(...).result
            crank_angle_deg=th, pressure=np.broadcast_to(1e5 * (2.2e-4 / v), (1, 2, 1, 720)),
            omega=np.broadcast_to(314.0 + np.cos(np.deg2rad(th)), (1, 2, 720)),
            cycle_duration_s=np.full((1, 2), 0.04))
        t = record_targets(types.SimpleNamespace(result=res, meta={}))
        t.pressure.shape, bool(t.motored[0])                   # ((1, 720), True)
        ```
    """
    datasets = records if isinstance(records, (list, tuple)) else [records]
    if not datasets:
        raise ValueError("records: give at least one dataset (je.io.load of an imported file).")
    theta = -360.0 + step_deg * np.arange(int(round(720.0 / step_deg)))
    rows = []
    for k, ds in enumerate(datasets):
        if getattr(ds, "result", None) is None or getattr(ds.result, "pressure", None) is None:
            raise ValueError(
                f"records[{k}]: not a dataset with a pressure record; pass je.io.load(path)."
            )
        th = np.asarray(ds.result.crank_angle_deg, float).reshape(
            -1, ds.result.crank_angle_deg.shape[-1]
        )[0]
        for name, motored, p, om, dur, ok in _entries(ds, k):
            if ok.sum() < 1:
                raise ValueError(
                    f"{name}: no valid cycle (cycle_valid all False or NaN pressure/speed); "
                    "re-import it or leave it out."
                )
            pm = np.mean(p[ok], 0)
            rip = np.mean(np.asarray(ripple(om[ok])), 0)
            pm = np.interp(theta, th, pm)
            rip = np.asarray(ripple(np.interp(theta, th, rip)))
            cyc_mean = np.mean(om, -1)
            if dur is not None and ok.sum() >= 2:
                t_mid = np.nancumsum(dur) - 0.5 * dur  # a lost cycle keeps the later times
                decel = -float(np.polyfit(t_mid[ok], cyc_mean[ok], 1)[0])
            else:
                decel = math.nan
            if motored is None:
                i_m, i_p = np.searchsorted(theta, [-20.0, 20.0])
                motored = bool(pm[i_p] < 1.1 * pm[i_m])
            rows.append(
                (
                    name,
                    pm,
                    rip,
                    float(np.mean(cyc_mean[ok]) * 30 / math.pi),
                    decel,
                    bool(motored),
                    int(ok.sum()),
                )
            )
    names, p, r, rpm, dec, mot, nc = zip(*rows)
    p, r = np.stack(p), np.stack(r)
    return RecordTargets(
        names=tuple(names),
        theta=theta,
        pressure=p,
        ripple=r,
        speed_rpm=np.array(rpm),
        decel=np.array(dec),
        motored=np.array(mot),
        n_cycles=np.array(nc),
        peak_pa=np.max(p, -1),
        ripple_rms=np.sqrt(np.mean(r**2, -1)),
    )


@dataclasses.dataclass(frozen=True)
class SimSettings:
    """How each record is simulated: integration step (deg) and warm-up cycles (the speed held
    in all but the last); one recorded cycle, `ripple_weight` on the speed rows (0.1: on real
    records the part of the ripple the crank model lacks would outweigh the pressure rows).

    !!! example
        ```python
        from fit.twin import SimSettings
        settings = SimSettings(step_deg=0.5, ripple_weight=2.0)
        ```
    """

    step_deg: float = 1.0
    warmup_cycles: int = 2
    ripple_weight: float = 0.1


def simulate_twin(spec, shared, own, speed_rpm, motored, settings: SimSettings):
    """One record's cycle from the values (not z) of the unknowns; a `je.SimResult`.

    `shared` [4] see `fit.twin.SHARED`, `own` [5] see `fit.twin.OWN`; the dynamometer model
    holds `speed_rpm`; `motored` (0/1) releases no heat.

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je
        from fit.twin import SimSettings, simulate_twin
        spec = je.presets.get("si-1cyl")
        res = simulate_twin(spec, jnp.array([1.0, 10.0, 0.141, 1.0]),   # one je.simulate(...)
                            jnp.array([0.8, -20.0, 50.0, 2.0, 500.0]), 3000.0, 0.0, SimSettings())
        res.pressure.shape                  # (1, 1, 720)
        ```
    """
    s = apply_shared(spec, shared)
    op = je.OperatingPoint(speed_rpm=speed_rpm, intake_pressure_bar=own[0])
    w = je.Wiebe(start_deg=own[1], duration_deg=own[2], m=own[3], energy_j=own[4] * (1.0 - motored))
    return je.simulate(
        s,
        op,
        n_cycles=1,
        warmup_cycles=settings.warmup_cycles,
        step_deg=settings.step_deg,
        output_step_deg=settings.step_deg,
        wiebe=w,
        key=jax.random.key(0),
    )


def twin_forward(spec, settings, z_shared, z_own, box, target):
    """One record's residual rows [2 S] and its `je.SimResult`: the pressure error / measured
    peak, then the ripple error / measured ripple RMS times `settings.ripple_weight` (0 where
    the record has NaN).

    `box` = (shared lo, shared hi, own lo, own hi); `target` = (pressure [S], ripple [S],
    speed_rpm, motored, peak, ripple_rms[, group]) of this record; with `group` (an int, -1
    for none) the simulated cycle is moved by the TDC shift `shared[4 + group]` into the
    measurement's angle frame (`fit.twin.tdc`) before it is compared (the returned
    `je.SimResult` stays in the engine's own frame).

    !!! example
        ```python
        import jax.numpy as jnp, numpy as np, jaxengine as je
        from fit.twin import SimSettings, TwinBounds, twin_forward
        spec = je.presets.get("genset-196")
        lo, hi = TwinBounds().shared_box(spec)
        lo_o, hi_o = TwinBounds().own_box(np.array([300.0]))
        p, rip = jnp.full(720, 1e5), jnp.zeros(720)                   # measured mean cycle
        r, res = twin_forward(spec, SimSettings(), jnp.zeros(4), jnp.zeros(5),  # je.simulate(...)
                              (lo, hi, lo_o[0], hi_o[0]), (p, rip, 3000.0, 0.0, 1e5, 1.0))
        r.shape                              # (1440,)
        ```
    """
    lo_s, hi_s, lo_o, hi_o = box
    p_meas, r_meas, rpm, motored, peak, rrms = target[:6]
    shared = to_value(z_shared, lo_s, hi_s)
    res = simulate_twin(spec, shared, to_value(z_own, lo_o, hi_o), rpm, motored, settings)
    p = res.pressure[0, 0]
    rip = ripple(res.omega[0])
    if len(target) > 6 and shared.shape[0] > 4:
        g = target[6]
        shift = jnp.where(g >= 0, shared[4 + jnp.clip(g, 0, shared.shape[0] - 5)], 0.0)
        p, rip = shift_angle(p, shift), ripple(shift_angle(rip, shift))
    ep = jnp.where(jnp.isfinite(p_meas), (p - jnp.nan_to_num(p_meas)) / peak, 0.0)
    er = jnp.where(jnp.isfinite(r_meas), (rip - jnp.nan_to_num(r_meas)) / rrms, 0.0)
    return jnp.concatenate([ep, settings.ripple_weight * er]), res


def twin_residual(spec, settings, z_shared, z_own, box, target):
    """The residual rows of `twin_forward` alone (what the Jacobian differentiates); the same
    arguments (see its example)."""
    return twin_forward(spec, settings, z_shared, z_own, box, target)[0]
