"""`identify_engine`: a calibrated twin of a real engine from its recordings.

Levenberg-Marquardt on the mean cycle of every fitted record through `je.simulate`, with the
Jacobian by forward-mode autodiff (`jax.jacfwd`) per record: its rows depend on the four
engine-wide unknowns and its own five only (`fit.twin.parameters`), so each record takes nine
tangents and the normal equations are assembled from the blocks. Then the friction from the
run-downs (`fit.twin.runs`), the load torque that holds each record's speed, and the scores of
held-out records, simulated from their operating data alone.
"""

import math
import time
import types

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je
from fit.twin.holdout import (
    baseline_cycles,
    entry_ops,
    holdout_index,
    operating_features,
    predict_laws,
)
from fit.twin.objective import SimSettings, record_targets, ripple, twin_forward, twin_residual
from fit.twin.parameters import (
    SHARED,
    TwinBounds,
    apply_shared,
    shared_guess,
    to_value,
    to_z,
    value_slope,
)
from fit.twin.report import TwinFit, score_records
from fit.twin.runs import effective_inertia, rundown_friction
from fit.twin.tdc import shift_angle, tdc_groups


def _first_guess(spec, tg):
    """Per record [n, 5]: intake pressure from the cylinder pressure at BDC of the intake
    stroke, the Wiebe law of the mean cycle from `fit.identify_wiebe` (defaults for motored)."""
    from fit.wiebe.from_pressure import identify_wiebe

    n = len(tg.names)
    i_bdc = int(np.argmin(np.abs(tg.theta + 180.0)))
    p_in = np.clip(tg.pressure[:, i_bdc] / 1e5, 0.2, 1.5)
    own = np.tile([0.0, -20.0, 50.0, 2.0, 1.0], (n, 1))
    own[:, 0] = p_in
    fired = np.nonzero(~tg.motored)[0]
    if fired.size:
        res = types.SimpleNamespace(
            pressure=np.nan_to_num(tg.pressure[fired])[:, None, None, :],
            crank_angle_deg=tg.theta,
            cycle_duration_s=(120.0 / tg.speed_rpm[fired])[:, None],
        )
        w = identify_wiebe(spec, res, twist_rad=None).wiebe
        law = np.stack(
            [
                np.asarray(getattr(w, k)).reshape(-1)
                for k in ("start_deg", "duration_deg", "m", "energy_j")
            ],
            -1,
        )
        law[:, 3] = np.where(np.isfinite(law[:, 3]) & (law[:, 3] > 1), law[:, 3], 100.0)
        own[fired, 1:] = np.where(np.isfinite(law), law, own[fired, 1:])
    return own


@eqx.filter_jit
def _forward(spec, settings, zs, zo, box, tgt):
    f = lambda b, lo, hi, t: twin_forward(spec, settings, zs, b, (box[0], box[1], lo, hi), t)
    return jax.vmap(f)(zo, box[2], box[3], tgt)


@eqx.filter_jit
def _jacobians(spec, settings, zs, zo, box, tgt):
    def one(b, lo, hi, t):
        res = lambda a, c: twin_residual(spec, settings, a, c, (box[0], box[1], lo, hi), t)
        both = lambda a, c: (res(a, c), res(a, c))
        (js, jo), r = jax.jacfwd(both, argnums=(0, 1), has_aux=True)(zs, b)
        return r, js, jo

    return jax.vmap(one)(zo, box[2], box[3], tgt)


def _fitted_groups(names, scope, train):
    """TDC groups [n] (-1: none) and their labels, keeping only groups with a fitted record."""
    raw, labels = tdc_groups(names, scope)
    kept = [g for g in range(len(labels)) if np.any(raw[np.asarray(train)] == g)]
    group = np.array([kept.index(g) if g in kept else -1 for g in raw], int)
    return group, tuple(labels[g] for g in kept)


def _target_arrays(tg, group):
    # a record without a speed ripple (a speed held by a motoring dyno) scores pressure only:
    # its ripple rows get a scale that makes them vanish
    omega = tg.speed_rpm * math.pi / 30
    rrms = np.where(tg.ripple_rms > 1e-6 * omega, tg.ripple_rms, 1e30)
    return tuple(
        jnp.asarray(a)
        for a in (
            tg.pressure,
            tg.ripple,
            tg.speed_rpm,
            tg.motored.astype(float),
            tg.peak_pa,
            rrms,
            group,
        )
    )


def _lm(problem, zs, zo, train, max_steps, progress):
    """Levenberg-Marquardt on the records `train` with the block Jacobian (trial costs over all
    records, the held-out rows ignored, so one compiled forward serves every evaluation).
    Returns (zs, zo, RMS history, J^T J, residual variance, steps, message)."""
    spec, settings, box, tgt = problem
    train = np.asarray(train)
    pick = lambda a: a[train]
    box_t = (box[0], box[1], pick(box[2]), pick(box[3]))
    tgt_t = tuple(pick(a) for a in tgt)
    n, k = len(train), zo.shape[1]
    p_sh = zs.shape[0]

    def cost_of(a, b):
        r, _ = _forward(spec, settings, jnp.asarray(a), jnp.asarray(b), box, tgt)
        r = np.asarray(r)[train]
        return float(np.sum(r**2)), r.size

    lam, history, msg, steps, rel = 1e-2, [], "max_steps reached", 0, 1.0
    cost, rows = cost_of(zs, zo)
    history.append(math.sqrt(cost / rows))
    size = p_sh + n * k
    jtj = np.eye(size)
    for steps in range(1, max_steps + 1):
        out = _jacobians(spec, settings, jnp.asarray(zs), jnp.asarray(zo[train]), box_t, tgt_t)
        r, js, jo = (np.asarray(a) for a in out)
        jtj = np.zeros((size, size))
        g = np.zeros(size)
        for i in range(n):
            blk = np.concatenate([js[i], jo[i]], 1)
            cols = np.r_[np.arange(p_sh), p_sh + i * k + np.arange(k)]
            jtj[np.ix_(cols, cols)] += blk.T @ blk
            g[cols] += blk.T @ r[i]
        d = np.diag(jtj).copy()
        d = np.maximum(d, 1e-9 * max(d.max(), 1e-30))
        accepted = False
        for _ in range(6):
            step = -np.linalg.solve(jtj + lam * np.diag(d), g)
            a = zs + step[:p_sh]
            b = zo.copy()
            b[train] += step[p_sh:].reshape(n, k)
            c_new, _ = cost_of(a, b)
            if np.isfinite(c_new) and c_new < cost:
                rel = (cost - c_new) / cost
                zs, zo, cost, lam, accepted = a, b, c_new, max(lam * 0.3, 1e-7), True
                break
            lam *= 10.0
        history.append(math.sqrt(cost / rows))
        if progress:
            progress(steps, max_steps)
        if not accepted:
            msg = "no further decrease (a minimum within the bounds)"
            break
        if rel < 1e-4:
            msg = "relative decrease below 1e-4"
            break
    return zs, zo, history, jtj, cost / max(rows - size, 1), steps, msg


def identify_engine(
    records,
    spec_guess,
    *,
    holdout=None,
    operating=None,
    bounds=None,
    settings=None,
    max_steps=15,
    tdc_shift="none",
    progress=None,
):
    """Identify a twin of a real engine from its recordings (measured or simulated datasets).

    **Arguments:**
    - `records`: a `je.io.Dataset` or a list of them (`je.io.load` of `jaxengine import` or
      `jaxengine simulate` output); every entry is one record, reduced to its mean valid cycle.
    - `spec_guess`: the starting `EngineSpec` (geometry from the data sheet; its values are the
      bounds' centre for CR and conrod).
    - `holdout`: records (indices or file names) left out of the fit and scored from their
      operating data alone.
    - `operating`: operating data [n_records] or [n_records, k] besides the measured mean speed
      (e.g. the electrical load), from which held-out records are predicted (a least-squares
      plane through the fitted records of their kind, the Wiebe law as its 10/50/90 % burn
      angles, `fit.twin.holdout.predict_laws`).
    - `bounds`: a `fit.twin.TwinBounds`; `settings`: a `fit.twin.SimSettings`;
      `max_steps`: Levenberg-Marquardt steps; `progress`: a `(done, total)` callable.
    - `tdc_shift`: the import's TDC as an unknown, one shift (deg) per folder of the records'
      files ("per-folder"), one for all ("engine") or none ("none", the default: the shift is
      not yet recovered on simulated records with a known one); the twin's cycle is moved by it
      into the measurement's angle frame (`fit.twin.tdc`). A held-out record takes its
      folder's shift (none when no fitted record shares its folder).

    **Returns:** a `fit.twin.TwinFit` (the fitted spec, identified values with 1-sigma, per
    record laws, load torque, scores against the baseline).

    !!! example
        ```python
        import jax, jax.numpy as jnp, numpy as np, jaxengine as je, fit
        spec = je.presets.get("si-1cyl")
        ops = je.OperatingPoint(speed_rpm=jnp.array([2500.0, 3000.0]),
                                intake_pressure_bar=jnp.array([0.6, 0.9]))
        res = jax.vmap(lambda o: je.simulate(spec, o, n_cycles=2, key=jax.random.key(0),
                                             step_deg=1.0))(ops)
        ds = je.io.Dataset(ops=ops, result=res, sensors={}, spec=spec, meta={})
        tw = fit.identify_engine(ds, spec, max_steps=1)
        print(tw.summary())
        ```
    """
    t0 = time.perf_counter()
    bounds = TwinBounds() if bounds is None else bounds
    settings = SimSettings() if settings is None else settings
    tg = record_targets(records, step_deg=settings.step_deg)
    n = len(tg.names)
    hold = holdout_index(holdout, tg.names)
    train = [i for i in range(n) if i not in hold]
    if not train:
        raise ValueError("holdout: every record is held out; keep at least one to fit.")
    if not (~tg.motored[train]).any():
        raise ValueError(
            "records: no fired record to fit (all motored); the twin needs combustion cycles."
        )
    feats = operating_features(tg.speed_rpm, operating)
    group, labels = _fitted_groups(tg.names, tdc_shift, train)
    own0 = _first_guess(spec_guess, tg)
    lo_s, hi_s = bounds.shared_box(spec_guess, len(labels))
    lo_o, hi_o = bounds.own_box(own0[:, 4])
    box = tuple(jnp.asarray(a) for a in (lo_s, hi_s, lo_o, hi_o))
    tgt = _target_arrays(tg, group)
    problem = (spec_guess, settings, box, tgt)
    zs_guess = to_z(shared_guess(spec_guess, len(labels)), lo_s, hi_s)
    zs, zo, history, jtj, sigma2, steps, msg = _lm(
        problem, zs_guess, to_z(own0, lo_o, hi_o), train, max_steps, progress
    )
    shared = np.asarray(to_value(zs, lo_s, hi_s))
    own = predict_laws(
        np.asarray(to_value(jnp.asarray(zo), lo_o, hi_o)),
        feats,
        train,
        hold,
        tg.motored,
        m_range=bounds.m,
    )
    zo = to_z(own, lo_o, hi_o)
    p_sh = zs.shape[0]
    cov = np.linalg.pinv(jtj)[:p_sh, :p_sh] * sigma2
    std = np.sqrt(np.maximum(np.diag(cov), 0)) * value_slope(zs, lo_s, hi_s)
    # run-downs: the twin's loss torque at each record's speed, then the friction constant
    _, sim = _forward(spec_guess, settings, jnp.asarray(zs), jnp.asarray(zo), box, tgt)
    e = sim.energy
    loss = np.asarray(e.friction_work - e.gas_work)[:, 0] / (4 * math.pi)
    use = np.zeros(n, bool)
    use[train] = tg.motored[train] & (tg.n_cycles[train] >= 3)
    fitted = apply_shared(spec_guess, jnp.asarray(shared))
    a, a_std, measured_loss = rundown_friction(fitted, tg.decel, loss, use)
    guess_a = eqx.tree_at(lambda s: s.friction.constant, spec_guess, jnp.asarray(a))
    _, sim = _forward(guess_a, settings, jnp.asarray(zs), jnp.asarray(zo), box, tgt)
    spec = eqx.tree_at(lambda s: s.friction.constant, fitted, jnp.asarray(a))
    g = spec_guess.geometry
    vol = np.asarray(
        je.kinematics.volume(
            tg.theta,
            bore=g.bore,
            stroke=g.stroke,
            conrod=g.conrod,
            compression_ratio=g.compression_ratio,
            pin_offset=g.pin_offset,
        )
    )
    score = lambda p, r: score_records(tg.theta, p, tg.pressure, r, tg.ripple, vol, tg.motored)
    # the twin's cycles in the measurement's angle frame (each record's TDC shift)
    shift = np.r_[shared[len(SHARED) :], 0.0][group][:, None]  # group -1: the appended 0
    p_tw = np.asarray(shift_angle(sim.pressure[:, 0, 0], shift))
    rip_tw = np.asarray(ripple(shift_angle(ripple(sim.omega[:, 0]), shift)))
    scores = score(p_tw, rip_tw)
    # baseline: the guess's correlations (fired), the guess motored (motored records)
    p_b, rip_b = baseline_cycles(spec_guess, settings, tg.speed_rpm, entry_ops(records, n))
    _, sim_m = _forward(
        spec_guess, settings, jnp.asarray(zs_guess), jnp.asarray(to_z(own0, lo_o, hi_o)), box, tgt
    )
    m = tg.motored
    p_b[m] = np.asarray(sim_m.pressure[:, 0, 0])[m]
    rip_b[m] = np.asarray(ripple(sim_m.omega[:, 0]))[m]
    base = score(p_b, rip_b)
    fitted_names = (*SHARED, *(f"tdc_shift_deg:{lb}" for lb in labels))
    at_b = tuple(nm for nm, z in zip(fitted_names, np.asarray(zs)) if abs(math.tanh(z)) > 0.99)
    j_eff = effective_inertia(spec)
    names = (*fitted_names, "total_inertia", "friction_constant")
    values = (*shared, j_eff, a)
    stds = (*std, std[0] / shared[0] * j_eff, a_std)
    return TwinFit(
        spec=spec,
        shared=dict(zip(names, map(float, values))),
        shared_std=dict(zip(names, map(float, stds))),
        names=tg.names,
        motored=tg.motored,
        holdout=hold,
        own=own,
        load_torque=np.asarray(sim.load_torque[:, 0]),
        rundown_loss_torque=measured_loss,
        scores=scores,
        baseline_scores=base,
        iterations=steps,
        cost_history=tuple(history),
        converged=msg != "max_steps reached",
        message=msg,
        at_bounds=at_b,
        wall_s=time.perf_counter() - t0,
        traces={
            "theta": tg.theta,
            "measured_pressure": tg.pressure,
            "twin_pressure": p_tw,
            "baseline_pressure": p_b,
            "measured_ripple": tg.ripple,
            "twin_ripple": rip_tw,
            "baseline_ripple": rip_b,
        },
    )
