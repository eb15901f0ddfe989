"""Synthetic torque (paper 002, eq. 5, corrected): the crank speed freed of the mass torque.

Summed over a free-free chain, 1^T K = 1^T C = 0, so the paper's eq. 5 as written loses the
spring and damper terms and with one measured speed for every mass the identified C and K play
no part. What the sum does leave is

    T_synth = sum_i ( J_i(theta_i) theta_i'' - T_mass,i(theta_i, theta_i') )
            = sum_c T_gas,c - T_friction - T_load        (Lagrangian, docs/formulation.md)

with J_i(theta) = J_i + sum of m_B r^2 + m_A x'(theta_c)^2 over the throws on mass i and
T_mass,c = -m_A x'(theta_c) x''(theta_c) theta_c'^2. The per-mass motions theta_i are what the
crank model is needed for. Two variants:

- "flexible": a regularised inverse of the sensor transfer. Around cylinder c's firing TDC the
  excitation is that cylinder's torque on its throw, so the speed of the sensor mass s is
  V_s(w) = H_sc(w) U_c(w) through the linear chain M q'' + C q' + K q = e_c u (mean inertias).
  U_c = conj(H_sc) V_s / (|H_sc|^2 + lambda) (Tikhonov, lambda = |H_rigid(w_cut)|^2, a
  second-order low-pass at the cut-off order for a rigid crank), and every mass's motion follows
  as Theta_i = G_ic U_c; then the sum above is evaluated with those motions. Cylinder c's window
  is taken from its own inverse.
- "rigid": every theta_i is the measured angle (theta_i'' = the measured acceleration,
  differentiated with the same low-pass), the sum collapses to J(theta) theta'' - T_mass.

The record is treated as stationary (one mean speed Omega, so angle and time are proportional:
d/dt = Omega d/dphi): it is meant for the paper's steady operating points.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxengine.physics import kinematics


WINDOW_DEG = tuple(float(a) for a in np.arange(-36.0, 37.0, 6.0))
"""The 13 crank angles (deg after each firing TDC) at which the LOLIMOT input is sampled: the
-40..+40 deg window at 6 deg resolution (paper 002)."""


class SyntheticTorque(eqx.Module):
    """Synthetic torque of a record.

    - `trace`: [C, S] N m on the uniform crank grid of cylinder 1's axis (each sample from the
      inverse of the cylinder whose firing TDC is nearest).
    - `windows`: [C, n_cyl, W] N m at `window_deg` after each cylinder's firing TDC in cycle k
      (cylinder c's cycle-k TDC is at 720 k + phi_c, phi_c in [0, 720)); NaN where the window
      leaves the record.
    - `window_deg`: [W] deg after firing TDC.
    - `angle_deg`: [S] the grid; `variant`: "flexible" or "rigid".
    """

    trace: Float[Array, "cycles samples"]
    windows: Float[Array, "cycles cyl window"]
    window_deg: Float[Array, " window"]
    angle_deg: Float[Array, " samples"]
    variant: str = eqx.field(static=True)


def crank_speed(edge_time_s, edge_angle_deg, *, n_cycles: int, step_deg: float = 1.0):
    """Speed on a uniform crank grid from captured edge times (encoder lines or wheel teeth).

    `edge_time_s` [..., n] (s, float64; NaN for edges not captured) at the continuous nominal
    angles `edge_angle_deg` [n] (deg on cylinder 1's axis; cycle k adds 720 k). A cubic spline
    t(phi) through the edges gives omega = 1 / t'(phi) on the grid -360 + step_deg * i of every
    cycle (NaN outside the captured edges). Returns [..., n_cycles, 720 / step_deg] rad/s.

    !!! example
        ```python
        import jaxengine as je, estimators
        from jaxengine.sensors import synthetic_result
        res = synthetic_result(speed_rpm=2000.0, ripple=0.02, n_cycles=3)  # or je.simulate(...)
        tt = je.sensors.toothed_wheel(res, je.sensors.ToothedWheel("60-2"), timer_hz=1e6)
        angle = tt.tooth_angle_deg + 720.0 * tt.tooth_cycle
        omega = estimators.crank_speed(tt.tooth_time, angle, n_cycles=res.omega.shape[0])
        ```
    """
    from scipy.interpolate import CubicSpline

    t = np.asarray(edge_time_s, dtype=np.float64)
    a = np.asarray(edge_angle_deg, dtype=np.float64)
    if a.ndim != 1 or t.shape[-1] != a.shape[0]:
        raise ValueError(
            f"crank_speed: edge_time_s [..., n] and edge_angle_deg [n] must agree; got "
            f"{t.shape} and {a.shape}"
        )
    n_s = 720.0 / step_deg
    if abs(n_s - round(n_s)) > 1e-9:
        raise ValueError(f"crank_speed: step_deg must divide 720, got {step_deg}")
    n_s = int(round(n_s))
    grid = (720.0 * np.arange(n_cycles)[:, None] + (-360.0 + step_deg * np.arange(n_s))).ravel()
    order = np.argsort(a, kind="stable")
    a, t = a[order], t[..., order]
    flat = t.reshape(-1, a.shape[0])
    out = np.full((flat.shape[0], grid.size), np.nan)
    for i, row in enumerate(flat):
        ok = np.isfinite(row)
        if ok.sum() < 4:
            continue
        spline = CubicSpline(np.deg2rad(a[ok]), row[ok])
        inside = (grid >= a[ok][0]) & (grid <= a[ok][-1])
        out[i, inside] = 1.0 / spline(np.deg2rad(grid[inside]), 1)
    return out.reshape(t.shape[:-1] + (n_cycles, n_s))


def chain_matrices(spec):
    """Mean inertia (dyno rotor on the load mass), damping and stiffness matrices."""
    from jaxengine.physics.crank import chain_apply, mean_inertia

    n = spec.crank.n_masses
    inertia = np.asarray(mean_inertia(spec), dtype=np.float64).copy()
    inertia[spec.crank.load_mass] += float(spec.dynamometer.inertia)
    eye = jnp.eye(n)
    K = np.asarray(chain_apply(jnp.asarray(spec.crank.stiffness), eye), dtype=np.float64)
    C = np.asarray(chain_apply(jnp.asarray(spec.crank.damping), eye), dtype=np.float64)
    return inertia, C, K


def _transfers(spec, w, sensor_mass):
    """Speed transfers G[m, i, f] from a torque on mass m to the speed of mass i at angular
    frequencies w [..., F] (rad/s); G = i w (K - w^2 M + i w C)^-1."""
    M, C, K = chain_matrices(spec)
    n = M.size
    s = 1j * np.asarray(w)[..., None, None]
    Z = K - (np.asarray(w)[..., None, None] ** 2) * np.diag(M) + s * C  # [..., F, n, n]
    Z = Z + 0j
    small = np.abs(np.asarray(w)) < 1e-12
    Z[small] = np.eye(n)  # DC handled apart (rigid-body mode)
    G = np.linalg.inv(Z) * s  # [..., F, n(i), n(m)] speed of i per torque on m
    G[small] = 0.0
    return G


def throw_terms(spec, theta_deg):
    """m_A x'^2, m_A x' x'' at own angles theta_deg [..., n_cyl], and the cycle mean m_A <x'^2>."""
    g = spec.geometry
    _, dx, ddx = kinematics.piston_derivatives(
        jnp.asarray(theta_deg), stroke=g.stroke, conrod=g.conrod, pin_offset=g.pin_offset
    )
    dx, ddx = np.asarray(dx, np.float64), np.asarray(ddx, np.float64)
    _, dx_cycle, _ = kinematics.piston_derivatives(
        jnp.linspace(-180.0, 180.0, 361)[:-1],
        stroke=g.stroke,
        conrod=g.conrod,
        pin_offset=g.pin_offset,
    )
    m_a = float(g.reciprocating_mass)
    mean_dx2 = float(np.mean(np.asarray(dx_cycle, np.float64) ** 2))  # as in mean_inertia
    return m_a * dx**2, m_a * dx * ddx, m_a * mean_dx2


def synthetic_torque(
    spec,
    omega,
    *,
    sensor_mass: int | None = None,
    variant: str = "flexible",
    cutoff_order: float = 30.0,
    window_deg=WINDOW_DEG,
) -> SyntheticTorque:
    """Synthetic torque T_synth = sum_i (J_i(theta_i) theta_i'' - T_mass,i) of a measured record.

    **Arguments:**
    - `spec`: the crank spec to use (fitted by `fit.identify_crank`, not the simulator's).
    - `omega`: [C, S] measured speed (rad/s) of the sensor mass on the uniform grid
      -360 + (720 / S) i deg of cylinder 1's axis, consecutive cycles of one steady operating
      point (e.g. from `crank_speed`). NaNs are not allowed.
    - `sensor_mass`: the mass the sensor sits on (default `spec.crank.sensor_mass`; the free-end
      encoder is `spec.crank.encoder_mass`).
    - `variant`: "flexible" (regularised inverse through the chain) or "rigid".
    - `cutoff_order`: regularisation: the engine order (per revolution) where the inverse is
      halved (Tikhonov; a second-order low-pass on a rigid crank).
    - `window_deg`: angles after firing TDC for `windows` (default 13 at 6 deg over -36..36).

    **Returns:** a `SyntheticTorque` (`trace` [C, S], `windows` [C, n_cyl, W]).

    !!! example
        ```python
        import jax, jaxengine as je, estimators
        spec = je.presets.get("dmb-i4")
        res = je.simulate(spec, je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.7),
                          n_cycles=10, key=jax.random.key(0))
        ts = estimators.synthetic_torque(spec, res.omega)            # sensor on the flywheel
        ts.windows.shape                                              # (10, 4, 13)
        rigid = estimators.synthetic_torque(spec, res.omega, variant="rigid")
        ```
    """
    if variant not in ("flexible", "rigid"):
        raise ValueError(f"synthetic_torque: variant={variant!r}; use 'flexible' or 'rigid'")
    w_meas = np.asarray(omega, dtype=np.float64)
    if w_meas.ndim != 2 or w_meas.shape[1] < 8:
        raise ValueError(
            f"synthetic_torque: omega must be [cycles, samples per cycle] (rad/s) of one "
            f"operating point, got shape {w_meas.shape}"
        )
    if not np.all(np.isfinite(w_meas)) or np.any(w_meas <= 0):
        raise ValueError(
            "synthetic_torque: omega holds NaN, inf or non-positive values; cut the record to "
            "the captured cycles (crank_speed gives NaN outside the edges)"
        )
    if not float(cutoff_order) > 0:
        raise ValueError(f"synthetic_torque: cutoff_order must be > 0, got {cutoff_order}")
    n_cyc, n_s = w_meas.shape
    step = 720.0 / n_s
    s_mass = spec.crank.sensor_mass if sensor_mass is None else int(sensor_mass)
    if not 0 <= s_mass < spec.crank.n_masses:
        raise ValueError(
            f"synthetic_torque: sensor_mass={s_mass} is not a mass of this crank "
            f"(0..{spec.crank.n_masses - 1})"
        )
    n = n_cyc * n_s
    v = w_meas.reshape(-1)
    phi = np.deg2rad(step) * np.arange(n)  # continuous angle from the record start (rad)
    big_omega = float(np.mean(v))
    # Linear trend apart (a slow drift of the mean speed), so the periodic FFT sees no jump.
    slope, intercept = np.polyfit(phi, v, 1)
    v0 = v - (slope * phi + intercept)
    spec_v = np.fft.rfft(v0)
    order = np.fft.rfftfreq(n, d=step / 360.0)  # cycles per revolution (engine orders)
    w = order * big_omega  # rad/s: order k turns k times per revolution
    M, _, _ = chain_matrices(spec)
    j_total = float(M.sum())
    w_cut = float(cutoff_order) * big_omega
    lam = 1.0 / (w_cut * j_total) ** 2  # |H_rigid(w_cut)|^2
    accel_trend = slope * big_omega  # d omega / dt of the trend (rad/s^2)

    g = spec.geometry
    firing = np.asarray(g.firing_angles_deg, dtype=np.float64)
    n_cyl = firing.size
    theta1 = -360.0 + step * np.arange(n)  # cylinder-1 axis, continuous over cycles
    own = np.mod(theta1[:, None] - firing[None, :] + 360.0, 720.0) - 360.0  # [n, n_cyl]
    ma_dx2, ma_dxddx, ma_mean = throw_terms(spec, own)
    cyl_mass = list(spec.crank.cylinder_mass)

    def total(speed, accel):
        """sum_i J_i(theta_i) theta_i'' - T_mass,i from per-mass speed/accel [n_masses, n]."""
        base = np.sum(M[:, None] * accel, axis=0)  # mean inertias
        thr_acc = accel[cyl_mass]  # [n_cyl, n]
        thr_w = speed[cyl_mass]
        varying = np.sum((ma_dx2.T - ma_mean) * thr_acc, axis=0)
        mass_torque = -np.sum(ma_dxddx.T * thr_w**2, axis=0)
        return base + varying - mass_torque

    if variant == "rigid":
        lowpass = 1.0 / (1.0 + (w / w_cut) ** 2)
        acc = np.fft.irfft(1j * w * spec_v * lowpass, n) + accel_trend
        speed = np.broadcast_to(v, (M.size, n))
        accel = np.broadcast_to(acc, (M.size, n))
        per_cyl = np.broadcast_to(total(speed, accel), (n_cyl, n))
    else:
        G = _transfers(spec, w, s_mass)  # [F, n_i, n_m]
        Gt = G[:, :, cyl_mass]  # [F, n_i, n_cyl]: speed of mass i per torque on throw c
        trend = (slope * phi + intercept)[None]
        lowpass = 1.0 / (1.0 + (w / w_cut) ** 2)
        rigid_acc = np.fft.irfft(1j * w * spec_v * lowpass, n) + accel_trend
        per_cyl = np.empty((n_cyl, n))
        for c in range(n_cyl):
            h = Gt[:, s_mass, c]
            thr_w = np.broadcast_to(v, (n_cyl, n))
            thr_a = np.broadcast_to(rigid_acc, (n_cyl, n))
            # Known inputs on every throw: the mass torque and the varying-inertia part moved to
            # the right-hand side, d_c = T_mass,c - m_A (x'^2 - <x'^2>) theta_c''; their response
            # is taken off the measured speed before the inverse (two passes: first from the
            # measured motion, then from the reconstructed one).
            for _ in range(2):
                d = -ma_dxddx.T * thr_w**2 - (ma_dx2.T - ma_mean) * thr_a
                spec_d = np.fft.rfft(d, axis=-1).T  # [F, n_cyl]
                known = np.einsum("fic,fc->fi", Gt, spec_d)  # [F, n_i]
                u = np.conj(h) * (spec_v - known[:, s_mass]) / (np.abs(h) ** 2 + lam)
                speeds = Gt[:, :, c] * u[:, None] + known  # [F, n_i]
                speed = np.fft.irfft(speeds.T, n, axis=-1) + trend
                accel = np.fft.irfft((1j * w[:, None] * speeds).T, n, axis=-1) + accel_trend
                thr_w, thr_a = speed[cyl_mass], accel[cyl_mass]
            per_cyl[c] = total(speed, accel)

    # Stitch: each sample from the cylinder whose firing TDC is nearest.
    nearest = np.argmin(np.abs(own), axis=1)
    trace = per_cyl[nearest, np.arange(n)].reshape(n_cyc, n_s)

    wd = np.asarray(window_deg, dtype=np.float64)
    phase = np.mod(firing, 720.0)
    pos = (
        720.0 * np.arange(n_cyc)[:, None, None] + phase[None, :, None] + wd[None, None, :] + 360.0
    ) / step  # fractional sample index on the continuous record
    lo = np.floor(pos).astype(int)
    frac = pos - lo
    inside = (lo >= 0) & (lo + 1 < n)
    lo_c = np.clip(lo, 0, n - 2)
    cyl = np.broadcast_to(np.arange(n_cyl)[None, :, None], pos.shape)
    vals = (1 - frac) * per_cyl[cyl, lo_c] + frac * per_cyl[cyl, lo_c + 1]
    windows = np.where(inside, vals, np.nan)
    return SyntheticTorque(
        trace=jnp.asarray(trace),
        windows=jnp.asarray(windows),
        window_deg=jnp.asarray(wd),
        angle_deg=jnp.asarray(-360.0 + step * np.arange(n_s)),
        variant=variant,
    )
