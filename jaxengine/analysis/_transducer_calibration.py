"""Pressure-transducer gain and per-cycle offset (pegging) from the recorded voltage.

The trace is u = o_c + p / g (V): gain g (Pa/V) of the transducer and amplifier, offset o_c (V)
drifting from cycle to cycle. On the closed compression the pressure is polytropic,
p = C V^-n, so u = o_c + (C/g) V^-n: a linear least-squares fit per cycle, with one exponent n
shared by all cycles (a grid over n, refined by a parabola: variable projection), gives each
o_c. That fixes the zero but not the gain, since C and g enter only as C/g. The gain needs an
absolute reference:

- `"exhaust"`: the exhaust stroke (240..330 deg) at the exhaust back-pressure, about ambient;
  valid at any load, also throttled;
- `"intake"`: intake BDC (-200..-160 deg) at the intake-manifold pressure (ambient only when
  unthrottled);
- an array: a simulated compression trace (Pa) of a twin of the engine; u = o_c + p_sim / g is
  fitted on the compression window per cycle.

Each estimate carries its standard uncertainty: the reference level's (given), the scatter
between cycles, and the offset's sensitivity to the fitted exponent.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._checks import check_angles, check_window, float_array


CALIBRATION_REASONS = (
    "ok",
    "no cycle with finite samples: repair or drop the NaN / infinite samples",
    "no compression: the voltage does not rise on the compression window (a dead or "
    "disconnected channel, an inverted amplifier, or the window is not before TDC)",
    "the polytropic exponent lies at the edge of its range: the window is not a clean "
    "compression (wrong TDC angle, combustion inside it, or outside the closed cycle); "
    "check compression_deg and the TDC",
    "the reference window's voltage is not above the fitted zero: the reference window or "
    "level is wrong for this record",
    "too few good cycles (fewer than min_cycles)",
)
"""Messages of `TransducerCalibration.reason` codes 0..5 (0: ok)."""

_WINDOWS = {"exhaust": (240.0, 330.0), "intake": (-200.0, -160.0)}
REFERENCE_LEVELS_PA = {"exhaust": (1.05e5, 0.05e5), "intake": (1.013e5, 0.03e5)}
"""The absolute level (Pa) and its standard uncertainty (Pa) of each named gain reference: the
part of a gain's uncertainty that averaging over cycles or files does not reduce."""
_LEVELS = REFERENCE_LEVELS_PA
_N_GRID = np.linspace(1.0, 1.7, 141)


class TransducerCalibration(eqx.Module):
    """Gain and pegging of a pressure transducer: p (Pa) = `gain_pa_per_v` (u - `offset_v`).

    `gain_pa_per_v`, `gain_std` (Pa/V); `offset_v`, `offset_std` [n_cycles] (V, NaN for a bad
    cycle); `polytropic_exponent`, `polytropic_exponent_std` of the compression; `cycle_ok`
    [n_cycles]; `ok` and `reason` (an index into `CALIBRATION_REASONS`); `reference` (how the gain
    was fixed).

    !!! example
        ```python
        import numpy as np, jaxengine as je
        from jaxengine.analysis import synthetic_cycle
        th = np.arange(-360.0, 360.0, 1.0)
        tr = synthetic_cycle(th, heat_j=0.0, p_exhaust_pa=1.05e5)
        u = 0.5 + tr["pressure"][None] / 2.0e6                       # 1 cycle, volts
        cal = je.analysis.calibrate_transducer(u, th, tr["volume"], compression_ratio=9.03)
        p = cal.pressure_pa(u)                                       # Pa, ~tr["pressure"]
        bool(cal.ok), cal.message()                                  # True, 'ok'
        ```
    """

    gain_pa_per_v: Float[Array, ""]
    gain_std: Float[Array, ""]
    offset_v: Float[Array, " cycles"]
    offset_std: Float[Array, " cycles"]
    polytropic_exponent: Float[Array, ""]
    polytropic_exponent_std: Float[Array, ""]
    cycle_ok: Bool[Array, " cycles"]
    ok: Bool[Array, ""]
    reason: Int[Array, ""]
    reference: str = eqx.field(static=True, default="exhaust")

    def pressure_pa(self, voltage):
        """Calibrated pressure (Pa) of `voltage` [n_cycles, n] (V)."""
        return self.gain_pa_per_v * (jnp.asarray(voltage) - self.offset_v[:, None])

    def message(self) -> str:
        """The reason in words."""
        return CALIBRATION_REASONS[int(self.reason)]


def _lin_fit(u, x, w):
    """Per-row least squares u = a + b x on the weights w (0/1), over the last axis (leading
    axes broadcast): (a, b, rss, var_a)."""
    sw = w.sum(-1)
    mx, mu = (w * x).sum(-1) / sw, (w * u).sum(-1) / sw
    dx, du = (x - mx[..., None]) * w, (u - mu[..., None]) * w
    sxx = (dx * dx).sum(-1)
    b = (dx * du).sum(-1) / sxx
    a = mu - b * mx
    rss = ((du - b[..., None] * dx) ** 2).sum(-1)
    s2 = rss / np.maximum(sw - 2, 1)
    var_a = s2 * (1 / sw + mx**2 / sxx)
    return a, b, rss, var_a


def _polytrope(u, lnv, w, good):
    """Shared exponent n (grid + parabola) and per-cycle zero offsets; (n, n_std, a, var_a,
    b, edge)."""
    # only the window's samples carry weight: the fits on them alone cost a tenth
    cols = w.any(axis=0)
    u, lnv, w = u[:, cols], lnv[:, cols], w[:, cols]
    # every exponent of the grid at once: [n_grid, cycles, window samples]
    rss = _lin_fit(u, np.exp(-_N_GRID[:, None, None] * lnv), w)[2][:, good].sum(-1)
    k = int(np.argmin(rss))
    edge = k in (0, len(_N_GRID) - 1)
    kc = min(max(k, 1), len(_N_GRID) - 2)
    r0, r1, r2 = rss[kc - 1 : kc + 2]
    h = _N_GRID[1] - _N_GRID[0]
    den = r0 - 2 * r1 + r2
    frac = 0.5 * (r0 - r2) / den if den > 0 else 0.0
    n = _N_GRID[kc] + h * float(np.clip(frac, -1, 1))
    # var(n) = 2 s^2 / RSS''(n) (Gauss-Newton), s^2 from the residual at the optimum
    dof = max(int(w[good].sum()) - 2 * int(good.sum()) - 1, 1)
    n_std = np.sqrt(2 * (r1 / dof) / (den / h**2)) if den > 0 else np.nan
    a, b, _, var_a = _lin_fit(u, np.exp(-n * lnv), w)
    return n, n_std, a, var_a, b, edge


def calibrate_transducer(
    voltage,
    crank_angle_deg,
    volume_m3,
    *,
    compression_ratio,
    reference="exhaust",
    reference_pa=None,
    reference_std_pa=None,
    reference_window_deg=None,
    compression_deg=(-100.0, -65.0),
    min_cycles=1,
) -> TransducerCalibration:
    """Transducer gain (Pa/V) and per-cycle offset (V) of `voltage` [n_cycles, n] on
    `crank_angle_deg` [n] (deg after firing TDC: find TDC first) with `volume_m3` [n] (m^3).

    The offset of each cycle makes its compression on `compression_deg` polytropic, one exponent
    for all cycles (module docstring); the gain maps a `reference` to its absolute level:
    `"exhaust"` (default: `reference_pa` 1.05e5 +- `reference_std_pa` 0.05e5 on 240..330 deg),
    `"intake"` (1.013e5 +- 0.03e5 on -200..-160 deg: the manifold pressure, pass it when
    throttled) or a simulated pressure array [n] or [n_cycles, n] (Pa; fitted on
    `reference_window_deg`, default `compression_deg`; `reference_std_pa` its uncertainty, default
    3 % of its mean there). `compression_ratio` is checked against the volume's V_max / V_min.
    Bad cycles (non-finite, no compression) are left out (`cycle_ok`); where no gain can be found
    `ok` is False and `reason` says why.

    !!! example
        ```python
        import numpy as np, jaxengine as je
        from jaxengine.analysis import synthetic_cycle
        th = np.arange(-360.0, 360.0, 1.0)
        tr = synthetic_cycle(th, heat_j=0.0, p_ivc_pa=1.0e5, p_exhaust_pa=1.05e5)
        u = 1.2 + tr["pressure"] / 2.5e6 + np.array([[0.0], [0.05]])   # 2 cycles, drifting zero
        cal = je.analysis.calibrate_transducer(u, th, tr["volume"], compression_ratio=9.03)
        float(cal.gain_pa_per_v), np.asarray(cal.offset_v)   # ~2.5e6 Pa/V, ~[1.2, 1.25] V
        ```
    """
    u = np.asarray(float_array(voltage, "voltage"), np.float64)
    if u.ndim == 1:
        u = u[None]
    if u.ndim != 2:
        raise ValueError(f"voltage must be [n_cycles, n_samples] (V), got shape {u.shape}")
    th = np.asarray(float_array(crank_angle_deg, "crank_angle_deg"), np.float64)
    check_angles(th, min_samples=8)
    v = np.asarray(float_array(volume_m3, "volume_m3"), np.float64)
    if th.shape[0] != u.shape[1] or v.shape[-1] != u.shape[1]:
        raise ValueError(
            f"voltage has {u.shape[1]} samples per cycle but crank_angle_deg has {th.shape[0]} "
            f"and volume_m3 {v.shape[-1]}: they must match"
        )
    # one volume for all cycles stays one row: the exponent grid's powers are taken once
    v_rows = v[None] if v.ndim == 1 else v
    v = np.broadcast_to(v, u.shape)
    if not np.all(np.isfinite(v)) or not np.all(v > 0):
        raise ValueError("volume_m3 must be finite and positive (m^3); is it in cm^3?")
    span_ratio = v.max(-1) / v.min(-1)
    if th[-1] - th[0] >= 359.0 and np.any(abs(span_ratio / compression_ratio - 1) > 0.05):
        raise ValueError(
            f"volume_m3 spans V_max/V_min = {float(span_ratio.min()):.3g} but "
            f"compression_ratio = {compression_ratio}: compute the volume from the same "
            "geometry (je.kinematics.volume)"
        )
    lo, hi = check_window(th, compression_deg, "compression_deg", min_samples=4)
    w = ((th >= lo) & (th <= hi)).astype(np.float64)[None].repeat(u.shape[0], 0)
    finite = np.all(np.isfinite(u), axis=-1)
    uf = np.where(finite[:, None], u, 0.0)
    lnv = np.log(v_rows)
    # compression: u rises with 1/V on the window (b > 0) by more than the noise
    _, b0, rss0, _ = _lin_fit(uf, 1 / v, w)
    inv = np.where(w > 0, 1 / v, np.nan)
    rise = b0 * (np.nanmax(inv, -1) - np.nanmin(inv, -1))
    noise = np.sqrt(rss0 / np.maximum(w.sum(-1) - 2, 1))
    good = finite & (rise > 10 * noise)
    reason = 0
    if not finite.any():
        reason = 1
    elif not good.any():
        reason = 2
    nan = np.full(u.shape[0], np.nan)
    n, n_std, off, var_off, sens = np.nan, np.nan, nan, nan, nan
    if reason == 0:
        n, n_std, off, var_off, _, edge = _polytrope(uf, lnv, w, good)
        if edge:
            reason = 3
        if np.isfinite(n_std):
            sens = _lin_fit(uf, np.exp(-(n + n_std) * lnv), w)[0] - off
        else:
            sens = np.zeros_like(off)
    gain, gain_std = np.nan, np.nan
    if reason == 0:
        gain, gain_std, off, var_off, ref_ok = _gain(
            uf,
            th,
            off,
            var_off,
            sens,
            good,
            reference,
            reference_pa,
            reference_std_pa,
            reference_window_deg,
            (lo, hi),
        )
        if not ref_ok:
            reason = 4
    if reason == 0 and good.sum() < min_cycles:
        reason = 5
    ok = reason == 0
    off_std = np.sqrt(var_off + sens**2)
    return TransducerCalibration(
        gain_pa_per_v=jnp.asarray(gain if ok else np.nan),
        gain_std=jnp.asarray(gain_std if ok else np.nan),
        offset_v=jnp.asarray(np.where(good, off, np.nan)),
        offset_std=jnp.asarray(np.where(good, off_std, np.nan)),
        polytropic_exponent=jnp.asarray(n),
        polytropic_exponent_std=jnp.asarray(n_std),
        cycle_ok=jnp.asarray(good),
        ok=jnp.asarray(ok),
        reason=jnp.asarray(reason, jnp.int32),
        reference=reference if isinstance(reference, str) else "simulated",
    )


def _gain(u, th, off, var_off, sens, good, reference, ref_pa, ref_std, ref_window, comp_window):
    """(gain, gain_std, offset, var_offset, ok) from a reference level or a simulated trace."""
    ng = int(good.sum())
    if isinstance(reference, str):
        if reference not in _WINDOWS:
            raise ValueError(
                f"reference={reference!r}: use 'exhaust', 'intake' or a simulated pressure "
                "array (Pa)"
            )
        lo, hi = check_window(th, ref_window or _WINDOWS[reference], "reference_window_deg")
        p_ref = _LEVELS[reference][0] if ref_pa is None else float(ref_pa)
        s_ref = _LEVELS[reference][1] if ref_std is None else float(ref_std)
        sel = (th >= lo) & (th <= hi)
        du = (u[:, sel].mean(-1) - off)[good]
        mean = du.mean()
        if not mean > 0:
            return np.nan, np.nan, off, var_off, False
        scatter = du.var(ddof=1) / ng if ng > 1 else var_off[good][0]
        # the exponent's error shifts every offset the same way: systematic, not averaged
        rel2 = (s_ref / p_ref) ** 2 + scatter / mean**2 + (np.mean(sens[good]) / mean) ** 2
        gain = p_ref / mean
        return gain, gain * np.sqrt(rel2), off, var_off, True
    p_sim = np.broadcast_to(np.asarray(float_array(reference, "reference"), np.float64), u.shape)
    if not np.all(np.isfinite(p_sim)):
        raise ValueError("reference (simulated pressure, Pa) holds NaN or infinite values")
    lo, hi = check_window(th, ref_window or comp_window, "reference_window_deg", min_samples=4)
    w = ((th >= lo) & (th <= hi)).astype(np.float64)[None] * good[:, None]
    # one gain for all cycles, an offset per cycle: u = o_c + p_sim / g
    sw = np.maximum(w.sum(-1), 1)
    mx, mu = (w * p_sim).sum(-1) / sw, (w * u).sum(-1) / sw
    dx, du = (p_sim - mx[:, None]) * w, (u - mu[:, None]) * w
    b = (dx * du).sum() / (dx * dx).sum()
    if not b > 0:
        return np.nan, np.nan, off, var_off, False
    a = mu - b * mx
    rss = ((du - b * dx) ** 2).sum()
    s2 = rss / max(w.sum() - ng - 1, 1)
    var_b = s2 / (dx * dx).sum()
    if ng > 1:  # the cycle-to-cycle scatter of each cycle's own slope, when larger
        b_c = (dx * du).sum(-1)[good] / (dx * dx).sum(-1)[good]
        var_b = max(var_b, b_c.var(ddof=1) / ng)
    s_ref = 0.03 * float(np.mean(mx[good])) if ref_std is None else float(ref_std)
    rel2 = var_b / b**2 + (s_ref / np.mean(mx[good])) ** 2
    var_a = s2 * (1 / sw + mx**2 / (dx * dx).sum(-1).clip(1e-300)) + (mx**2) * var_b
    return 1 / b, np.sqrt(rel2) / b, a, var_a, True
