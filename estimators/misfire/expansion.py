"""Misfire detection of a single-cylinder engine from its crank speed alone.

Segment-time detectors (`segment_time_misfire`) compare each firing interval with the one
before it; on one cylinder every interval is a whole cycle and a misfire shows only as a drift
of the mean speed, which a governor or a load step also makes. Here the statistic is a work
proxy of the cycle's own strokes: the speed gained across the firing TDC (from the bottom dead
centre before compression to the one after expansion) less the speed gained over the two
gas-exchange strokes of the same cycle, over the mean speed,

    s = [(w_B - w_A) - (w_end - w_B) - (w_A - w_start)] / w_mean       (dimensionless)

with w_A, w_B the mean speeds over +-`half_width_deg` about TDC - 180 and TDC + 180 deg and
w_start, w_end those over the cycle's first and last `2 half_width_deg`. The load and friction
torque brake both halves alike and cancel, so s is about the cycle's gross gas work over
J w^2 (compression and expansion, against the pumping of the exchange strokes): clearly
positive when the cycle fired, near zero or below when it misfired or was motored, whatever the
load, the governor or a run-down does to the mean speed. Each window's speed is its angle over
the time the crank takes to sweep it, so the noise of single tooth edges averages out.

The threshold is learnt from training records whose verdict is known (`expansion_threshold`):
midway between the lowest score of a fired training cycle and the highest of a misfired one; with
fired cycles only, midway between the lowest fired score and zero (a cycle without combustion does
no gas work), or, when a fired cycle scores below zero, below the lowest fired score by
`ONE_CLASS_MARGIN` times its distance from the fired median.
"""

import numpy as np


HALF_WIDTH_DEG = 45.0
"""Half width of each speed window about its bottom dead centre (deg)."""
ONE_CLASS_MARGIN = 1.0
"""With fired training cycles only, one of them scoring below zero: how far below the lowest
fired score the threshold lies, in units of that score's distance from the fired median."""


def _window_speed(theta, time_s, centre_deg, half_width_deg):
    """Mean speed (rad/s) over centre +- half_width of each cycle, from the time on the grid."""
    lo, hi = centre_deg - half_width_deg, centre_deg + half_width_deg
    t_lo = np.array([np.interp(lo, theta, t, left=np.nan, right=np.nan) for t in time_s])
    t_hi = np.array([np.interp(hi, theta, t, left=np.nan, right=np.nan) for t in time_s])
    dt = t_hi - t_lo
    return np.where(dt > 0, np.deg2rad(hi - lo) / np.where(dt > 0, dt, 1.0), np.nan)


def expansion_score(crank_angle_deg, time_s, *, half_width_deg=HALF_WIDTH_DEG) -> np.ndarray:
    """Each cycle's work proxy (the module's s), [n_cycles] (dimensionless; NaN where a window
    leaves the times given, e.g. the last cycle of a simulated wheel).

    **Arguments:** `crank_angle_deg` [n_angles] (deg, the cycle's grid, increasing, about
    -360..360 with the firing TDC at 0), `time_s` [n_cycles, n_angles] (s, when the crank
    passed each grid angle: a record's `time`, or `grid_times_from_edges` of a wheel) and the
    windows' `half_width_deg`.

    !!! example
        ```python
        import numpy as np
        from estimators.misfire.expansion import expansion_score
        theta = np.arange(-360.0, 360.0, 1.0)
        w = 300.0 * (1 + 0.02 * np.sin(np.deg2rad(theta) / 2))   # speeds up through TDC
        t = np.concatenate([[0.0], np.cumsum(np.deg2rad(1.0) / w[:-1])])
        float(expansion_score(theta, t[None])[0]) > 0            # True: a fired cycle
        ```
    """
    th = np.asarray(crank_angle_deg, np.float64)
    t = np.atleast_2d(np.asarray(time_s, np.float64))
    if th.ndim != 1 or th.size < 4 or t.shape[-1] != th.size:
        raise ValueError(
            f"expansion_score: time_s has shape {t.shape}, crank_angle_deg {th.shape}: give "
            "one time (s) per grid angle of each cycle"
        )
    hw = float(half_width_deg)
    w_a = _window_speed(th, t, -180.0, hw)
    w_b = _window_speed(th, t, 180.0, hw)
    w_start = _window_speed(th, t, th[0] + hw, hw)
    w_end = _window_speed(th, t, th[-1] - hw, hw)
    mean = 0.25 * (w_a + w_b + w_start + w_end)
    return (2.0 * (w_b - w_a) - (w_end - w_start)) / mean


def speed_drop_score(crank_angle_deg, time_s, *, half_width_deg=45.0) -> np.ndarray:
    """The trivial baseline's statistic: each cycle's mean-speed change from its first to its
    last `2 half_width_deg` of crank angle over their mean, [n_cycles] (dimensionless; a
    decelerating cycle is negative).

    !!! example
        ```python
        import numpy as np
        from estimators.misfire.expansion import speed_drop_score
        theta = np.arange(-360.0, 360.0, 1.0)
        w = np.linspace(300.0, 290.0, theta.size)                   # slowing down
        t = np.concatenate([[0.0], np.cumsum(np.deg2rad(1.0) / w[:-1])])
        float(speed_drop_score(theta, t[None])[0]) < 0              # True
        ```
    """
    th = np.asarray(crank_angle_deg, np.float64)
    t = np.atleast_2d(np.asarray(time_s, np.float64))
    first = _window_speed(th, t, th[0] + half_width_deg, half_width_deg)
    last = _window_speed(th, t, th[-1] - half_width_deg, half_width_deg)
    return (last - first) / (0.5 * (last + first))


def expansion_threshold(fired_scores, misfire_scores=()) -> tuple[float, dict]:
    """(threshold, what it was learnt from) for scores of training cycles: a cycle scoring
    below the threshold is a misfire. Midway between the lowest fired score and the highest
    misfired one when misfires are given and lie below; with fired scores only, midway between
    the lowest and zero (no gas work), or `ONE_CLASS_MARGIN` times the fired median's distance
    to the lowest fired score below it when that is not above zero.

    ValueError when there is no finite fired score, or when the misfired scores do not all lie
    below the fired ones (the statistic cannot tell them apart on these records).

    !!! example
        ```python
        from estimators.misfire.expansion import expansion_threshold
        thr, facts = expansion_threshold([0.02, 0.03, 0.025], [-0.02, -0.03])
        round(thr, 4)       # -0.0: midway between -0.02 and 0.02
        ```
    """
    f = np.asarray(fired_scores, np.float64).reshape(-1)
    m = np.asarray(misfire_scores, np.float64).reshape(-1)
    f, m = f[np.isfinite(f)], m[np.isfinite(m)]
    if f.size == 0:
        raise ValueError("expansion_threshold: no finite score of a fired training cycle")
    lo, med = float(f.min()), float(np.median(f))
    facts = {"n_fired": int(f.size), "fired_min": lo, "fired_median": med, "n_misfire": 0}
    if m.size:
        hi = float(m.max())
        facts.update(n_misfire=int(m.size), misfire_max=hi)
        if hi >= lo:
            raise ValueError(
                f"expansion_threshold: a misfired training cycle scores {hi:.4g}, above the "
                f"lowest fired one ({lo:.4g}); check the records' verdicts or their TDC"
            )
        return 0.5 * (lo + hi), facts
    if lo > 0.0:
        return 0.5 * lo, facts
    return lo - ONE_CLASS_MARGIN * max(med - lo, 1e-6), facts


def grid_times_from_edges(tooth_time, tooth_angle_deg, tooth_cycle, crank_angle_deg):
    """When the crank passed each grid angle of each cycle, [n_cycles, n_angles] (s, NaN
    outside the edges), linearly between the wheel's captured edges: `tooth_time` [n] (s),
    their nominal `tooth_angle_deg` [n] (deg on the cycle's grid) and `tooth_cycle` [n] (a
    `je.sensors.ToothTimes`' fields); the input of `expansion_score` for a simulated wheel.

    !!! example
        ```python
        import numpy as np
        from estimators.misfire.expansion import grid_times_from_edges
        ang = np.tile(np.arange(-360.0, 360.0, 6.0), 2)
        cyc = np.repeat([0, 1], 120)
        t = (ang + 720.0 * cyc + 360.0) / 18000.0                      # 3000 rpm
        grid_times_from_edges(t, ang, cyc, np.arange(-360.0, 360.0, 1.0)).shape   # (2, 720)
        ```
    """
    t = np.asarray(tooth_time, np.float64).reshape(-1)
    cont = np.asarray(tooth_angle_deg, np.float64) + 720.0 * np.asarray(tooth_cycle, np.float64)
    ok = np.isfinite(t) & np.isfinite(cont)
    order = np.argsort(cont[ok], kind="stable")
    a, tt = cont[ok][order], t[ok][order]
    th = np.asarray(crank_angle_deg, np.float64)
    n = int(np.max(np.asarray(tooth_cycle))) + 1 if t.size else 0
    grid = th[None, :] + 720.0 * np.arange(n)[:, None]
    return np.interp(grid, a, tt, left=np.nan, right=np.nan)
