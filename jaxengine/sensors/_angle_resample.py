"""Time to crank-angle resampling of a recorded channel, per cycle, from decoded edges (numpy)."""

import equinox as eqx
import numpy as np


def _f64(x):
    return np.asarray(x, dtype=np.float64)


class AngleResampled(eqx.Module):
    """A channel on a crank-angle grid, cycle by cycle (numpy, float64).

    **Fields:**
    - `angle_deg`: [n_angles] the grid within a cycle (deg; cycle `k` spans it + `k` x
      `cycle_deg`).
    - `values`: [n_cycles, ..., n_angles] the channel at the grid angles (its own units; the
      leading axes of a multi-channel signal kept after the cycle axis).
    - `omega`: [n_cycles, n_angles] angular speed (rad/s) at the grid angles.
    - `time_s`: [n_cycles, n_angles] the time at each grid angle (s).
    - `cycle`: [n_cycles] the cycle number `k` of each row.
    - `cycle_deg`: the cycle length (deg): 720 for a 4-stroke, 360 for a revolution.
    """

    angle_deg: np.ndarray = eqx.field(converter=_f64)
    values: np.ndarray = eqx.field(converter=_f64)
    omega: np.ndarray = eqx.field(converter=_f64)
    time_s: np.ndarray = eqx.field(converter=_f64)
    cycle: np.ndarray = eqx.field(converter=np.asarray)
    cycle_deg: float = eqx.field(static=True, default=720.0)


def resample_to_angle(
    time_s,
    signal,
    edge_times_s,
    edge_angles_deg,
    angle_grid_deg,
    *,
    cycle_deg: float = 720.0,
    max_edge_gap_deg: float | None = None,
) -> AngleResampled:
    """Put a channel sampled in time onto a crank-angle grid, one row per whole cycle.

    The crank angle between decoded edges is monotone: the time at each grid angle comes from a
    PCHIP interpolant of edge time against edge angle (monotone, so never folds back), and the
    channel is interpolated linearly in time at those instants. The speed is the inverse slope
    of a cubic spline of edge time against angle, whose integral over each tooth is that
    tooth's period (PCHIP's slope where the spline's is not positive). Only cycles whose whole
    grid lies between known edges, with no stretch of more than `max_edge_gap_deg` without an
    edge and within the channel's time range, are returned.

    **Arguments:**
    - `time_s`, `signal`: the channel's sample times (s, increasing) and values [..., n_samples].
    - `edge_times_s`, `edge_angles_deg`: decoded edges: times (s) and unwrapped crank angles
      (deg, increasing, NaN where unknown: those are dropped), e.g. from
      [`jaxengine.sensors.phase_angles`][] or `WheelDecoding.angle_deg` for the wheel's own angle.
    - `angle_grid_deg`: [n_angles] increasing angles within one cycle (deg), e.g.
      `np.arange(-360, 360, 0.5)`.
    - `cycle_deg`: cycle length (deg), 720 for a 4-stroke cycle.
    - `max_edge_gap_deg`: longest stretch without an edge in a kept cycle (deg); default 4 x the
      median edge spacing (a 60-2 gap of 3 pitches passes, a lost revolution does not).

    **Returns:** [`jaxengine.sensors.AngleResampled`][].

    **Raises:** `ValueError` naming the argument for mismatched shapes, fewer than four known
    edges, or no whole cycle within the record.

    !!! example
        ```python
        import numpy as np, jaxengine as je
        ang = np.arange(0.0, 4 * 720.0, 6.0)            # an edge every 6 deg, 4 cycles
        w = 6.0 * 1500.0                                  # 1500 rpm in deg/s
        te = ang / w
        t = np.arange(0.0, te[-1], 1e-5)                  # 100 kHz channel
        p = np.cos(np.deg2rad(w * t))                     # a signal known in angle
        r = je.sensors.resample_to_angle(t, p, te, ang, np.arange(0.0, 720.0, 1.0))
        r.values.shape, r.cycle                           # (3, 720), [0 1 2]
        ```
    """
    t = _f64(time_s).reshape(-1)
    sig = _f64(signal)
    if sig.shape[-1] != t.size:
        raise ValueError(
            f"signal has {sig.shape[-1]} samples on its last axis but time_s has {t.size}: give "
            "one time per sample."
        )
    te, ae = _f64(edge_times_s).reshape(-1), _f64(edge_angles_deg).reshape(-1)
    if te.shape != ae.shape:
        raise ValueError(
            f"edge_times_s ({te.size}) and edge_angles_deg ({ae.size}) differ in length: give "
            "one angle per edge."
        )
    keep = np.isfinite(te) & np.isfinite(ae)
    te, ae = te[keep], ae[keep]
    if te.size < 4:
        raise ValueError(
            f"edge_angles_deg: {te.size} known edges; resampling needs at least 4: decode a "
            "longer record."
        )
    if np.any(np.diff(ae) <= 0) or np.any(np.diff(te) <= 0):
        raise ValueError(
            "edge_angles_deg and edge_times_s must both increase edge by edge: pass the "
            "unwrapped angles of one record's decoded edges."
        )
    grid = _f64(angle_grid_deg).reshape(-1)
    if grid.size < 2 or np.any(np.diff(grid) <= 0):
        raise ValueError("angle_grid_deg must hold at least two increasing angles (deg).")
    spacing = np.diff(ae)
    max_gap = 4.0 * float(np.median(spacing)) if max_edge_gap_deg is None else max_edge_gap_deg
    k_lo = int(np.ceil((ae[0] - grid[0]) / cycle_deg))
    k_hi = int(np.floor((ae[-1] - grid[-1]) / cycle_deg))
    ks = np.arange(k_lo, k_hi + 1)
    if ks.size:
        a_first = grid[0] + cycle_deg * ks
        a_last = grid[-1] + cycle_deg * ks
        # The widest stretch without an edge that touches each cycle's grid.
        i0 = np.maximum(np.searchsorted(ae, a_first, side="right") - 1, 0)
        i1 = np.minimum(np.searchsorted(ae, a_last, side="left"), ae.size - 1)
        csum_bad = np.concatenate([[0], np.cumsum(spacing > max_gap)])
        ks = ks[csum_bad[i1] - csum_bad[i0] == 0]
    if ks.size == 0:
        raise ValueError(
            f"edge_angles_deg span {ae[0]:.1f}..{ae[-1]:.1f} deg: no whole cycle of "
            f"{cycle_deg:g} deg on the grid {grid[0]:g}..{grid[-1]:g} deg without a lost stretch; "
            "record longer or check the decoding."
        )
    # scipy.interpolate is imported here, not at module level: it costs ~1 s of every CLI start.
    from scipy.interpolate import CubicSpline, PchipInterpolator

    abs_ang = grid[None, :] + cycle_deg * ks[:, None]
    t_of = PchipInterpolator(ae, te)
    tg = t_of(abs_ang)
    inside = (tg[:, 0] >= t[0]) & (tg[:, -1] <= t[-1])
    ks, abs_ang, tg = ks[inside], abs_ang[inside], tg[inside]
    if ks.size == 0:
        raise ValueError(
            "time_s: the channel's samples cover no whole cycle of the decoded edges; pass the "
            "channel recorded with the wheel."
        )
    slope = CubicSpline(ae, te)(abs_ang, 1)
    folds = slope <= 0
    if folds.any():  # rare: a spline overshoot between uneven edges; PCHIP's slope is positive
        slope[folds] = t_of(abs_ang[folds], 1)
    omega = np.deg2rad(1.0) / slope
    lead = sig.shape[:-1]
    flat = sig.reshape(-1, t.size)
    vals = np.stack([np.interp(tg.ravel(), t, ch).reshape(tg.shape) for ch in flat], axis=1)
    vals = vals.reshape((ks.size,) + lead + (grid.size,))
    return AngleResampled(
        angle_deg=grid, values=vals, omega=omega, time_s=tg, cycle=ks, cycle_deg=cycle_deg
    )
