"""Records the twin did not see: their unknowns from the operating data, and the baseline.

A held-out record is simulated from what a user knows of it, the mean speed and the operating
data passed to `identify_engine` (e.g. the electrical load): its intake pressure and Wiebe law
come from the fitted records of the same kind (fired or motored), a least-squares plane in the
standardised operating data (the mean of the nearest when too few records span it). The
baseline is the spec guess with its own combustion correlations at the datasets' operating
points and the measured speed: the simulator as a user would run it with the data-sheet
geometry and no fit.
"""

import jax
import numpy as np

import jaxengine as je
from fit.twin.objective import ripple


def operating_features(speed_rpm, operating):
    """[n, 1 + k]: the measured mean speed and the operating data [n] or [n, k]."""
    speed = np.asarray(speed_rpm, float)[:, None]
    if operating is None:
        return speed
    f = np.asarray(operating, float)
    f = f[:, None] if f.ndim == 1 else f
    if f.shape[0] != speed.shape[0] or not np.all(np.isfinite(f)):
        raise ValueError(
            f"operating: give finite operating data [n_records={speed.shape[0]}, k] "
            f"(e.g. the load of each record), got shape {f.shape}."
        )
    return np.concatenate([speed, f], 1)


def predict_own(own, features, train, hold, motored, k=3):
    """`own` [n, 5] with the held-out rows predicted from the fitted records of the same kind
    (fired / motored; any kind when none): a least-squares plane in the standardised operating
    data when there are enough of them (one more than the features), else the mean of the k
    nearest.

    !!! example
        ```python
        import numpy as np
        from fit.twin.holdout import predict_own
        own = np.outer([0.5, 0.9, 0.7], np.ones(5))         # grows with the load
        feats = np.array([[3000.0, 0.0], [3000.0, 1.0], [3000.0, 0.5]])
        predict_own(own, feats, [0, 1], [2], np.zeros(3, bool))[2]   # 0.7 each (the plane)
        ```
    """
    out = np.array(own, float)
    f = np.asarray(features, float)
    sd = np.std(f[train], 0)
    z = (f - np.mean(f[train], 0)) / np.where(sd > 0, sd, 1.0)
    for h in hold:
        pool = [i for i in train if motored[i] == motored[h]] or list(train)
        zp = z[pool][:, np.std(z[pool], 0) > 0]  # the features that vary among them
        zh = z[h][np.std(z[pool], 0) > 0]
        if zp.shape[1] and len(pool) >= zp.shape[1] + 1:
            a = np.c_[np.ones(len(pool)), zp]
            coef = np.linalg.lstsq(a, out[pool], rcond=None)[0]
            out[h] = np.r_[1.0, zh] @ coef
        else:
            dist = np.linalg.norm(z[pool] - z[h], axis=-1)
            near = np.asarray(pool)[np.argsort(dist, kind="stable")[:k]]
            out[h] = np.mean(out[near], 0)
    return out


_A = 6.908  # any fixed Wiebe efficiency: the change of variables is exact both ways
_FRACTIONS = np.array([0.1, 0.5, 0.9])


def burn_angles(law):
    """Wiebe laws [..., 3] (start deg, duration deg, m) as their 10, 50, 90 % burn angles
    [..., 3] (deg after firing TDC): a held-out law is predicted in these, which vary smoothly
    with the operating point where start, duration and m trade off against each other.

    !!! example
        ```python
        import numpy as np
        from fit.twin.holdout import burn_angles, wiebe_of_burn_angles
        a = burn_angles(np.array([-20.0, 60.0, 2.0]))             # ~[-5.1, 7.9, 21.6]
        wiebe_of_burn_angles(a)                                    # [-20, 60, 2] back
        ```
    """
    w = np.asarray(law, float)
    k = (-np.log1p(-_FRACTIONS) / _A) ** (1.0 / (w[..., 2:3] + 1.0))
    return w[..., 0:1] + w[..., 1:2] * k


def wiebe_of_burn_angles(angles, m_range=(0.05, 20.0)):
    """Inverse of `burn_angles`: (start, duration, m) [..., 3] of 10/50/90 % angles [..., 3],
    m by bisection on the ratio of the late to the early burn interval (clipped to the ratio
    `m_range` allows)."""
    a = np.asarray(angles, float)
    ratio = (a[..., 2] - a[..., 1]) / np.maximum(a[..., 1] - a[..., 0], 1e-9)
    k = -np.log1p(-_FRACTIONS) / _A

    def r_of(m):
        c = k[:, None] ** (1.0 / (np.atleast_1d(m)[None] + 1.0))
        return (c[2] - c[1]) / (c[1] - c[0])

    lo, hi = np.full(ratio.shape, m_range[0]), np.full(ratio.shape, m_range[1])
    for _ in range(60):  # the ratio falls with m
        mid = 0.5 * (lo + hi)
        big = r_of(mid.ravel()).reshape(mid.shape) > ratio
        lo, hi = np.where(big, mid, lo), np.where(big, hi, mid)
    m = 0.5 * (lo + hi)
    c = k[None] ** (1.0 / (m.reshape(-1, 1) + 1.0))
    c = c.reshape(m.shape + (3,))
    dur = (a[..., 2] - a[..., 0]) / (c[..., 2] - c[..., 0])
    return np.stack([a[..., 0] - dur * c[..., 0], dur, m], -1)


def predict_laws(own, features, train, hold, motored, k=3, m_range=(0.05, 20.0)):
    """`predict_own` with the Wiebe law (columns 1-3 of `fit.twin.OWN`) predicted as its burn
    angles (`burn_angles`) and turned back into a law (m within `m_range`); intake pressure
    and energy as they are.

    !!! example
        ```python
        import numpy as np
        from fit.twin.holdout import predict_laws
        own = np.array([[0.5, -30.0, 60.0, 2.0, 200.0], [0.9, -20.0, 50.0, 3.0, 400.0],
                        [0.7, 0.0, 0.0, 0.0, 0.0]])
        feats = np.array([[3000.0, 0.0], [3000.0, 1.0], [3000.0, 0.5]])
        predict_laws(own, feats, [0, 1], [2], np.zeros(3, bool))[2]   # between the two
        ```
    """
    x = np.array(own, float)
    x[:, 1:4] = burn_angles(x[:, 1:4])
    out = predict_own(x, features, train, hold, motored, k=k)
    h = np.asarray(hold, int)
    out[h, 1:4] = wiebe_of_burn_angles(out[h, 1:4], m_range) if h.size else out[h, 1:4]
    keep = np.setdiff1d(np.arange(len(out)), h)
    out[keep] = np.asarray(own, float)[keep]
    return out


def holdout_index(holdout, names):
    """Indices of the held-out records, given as indices or (ends of) file names."""
    if holdout is None:
        return ()
    out = []
    for h in holdout:
        if isinstance(h, str):
            hits = [i for i, nm in enumerate(names) if nm == h or nm.endswith(h)]
            if not hits:
                raise ValueError(f"holdout: no record named {h!r}; the records are {list(names)}.")
            out += hits
        elif not 0 <= int(h) < len(names):
            raise ValueError(f"holdout: index {h} outside 0..{len(names) - 1}.")
        else:
            out.append(int(h))
    return tuple(sorted(set(out)))


def entry_ops(records, n):
    """The datasets' operating points, one per record (defaults where a dataset has none)."""
    datasets = records if isinstance(records, (list, tuple)) else [records]
    rows = []
    for ds in datasets:
        p = np.asarray(ds.result.pressure)
        m = p.shape[0] if p.ndim == 4 else 1
        ops = getattr(ds, "ops", None)
        if ops is None or np.size(ops.speed_rpm) != m:
            ops = je.OperatingPoint(speed_rpm=np.full(m, 2000.0))
        rows.append(ops)
    return jax.tree.map(lambda *a: np.concatenate([np.ravel(x) for x in a])[:n], *rows)


_OP_FIELDS = ("intake_pressure_bar", "spark_advance_deg", "afr", "intake_temperature_k")


def baseline_cycles(spec, settings, speed_rpm, ops):
    """The spec's own mean cycle at each record's operating point and measured speed:
    (pressure [n, S] Pa, ripple [n, S] rad/s), one vmapped simulation; operating-point fields
    a recording leaves NaN take `je.OperatingPoint()`'s defaults."""
    default = je.OperatingPoint()
    # a recorded dataset leaves what it did not measure NaN: the simulator's defaults stand in
    known = lambda f: np.where(
        np.isfinite(getattr(ops, f)), getattr(ops, f), float(getattr(default, f))
    )
    op = je.OperatingPoint(
        speed_rpm=np.asarray(speed_rpm, float), **{f: known(f) for f in _OP_FIELDS}
    )
    run = jax.jit(
        jax.vmap(
            lambda o: je.simulate(
                spec,
                o,
                n_cycles=1,
                warmup_cycles=settings.warmup_cycles,
                step_deg=settings.step_deg,
                output_step_deg=settings.step_deg,
                key=jax.random.key(0),
            )
        )
    )
    res = run(op)
    return np.array(res.pressure[:, 0, 0]), np.array(ripple(res.omega[:, 0]))
