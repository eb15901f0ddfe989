"""Wiebe identification from crank speed only: a virtual pressure sensor by model inversion.

Per operating point, every cycle's and cylinder's start, duration, m and energy are fitted so
that the coupled model's sensor speeds match the measured ones:

    Wiebe laws -> closed-cycle cylinder model (IVC..EVO, `jaxengine.reduced.closed_cycle`)
    -> gas torque -> crank train (`jaxengine.reduced.pressure_crank`, the identified
    `spec.crank`) -> sensor speeds.

Outside IVC..EVO the pressure is that of a reference simulation of the spec at the operating
point (`je.simulate`, the correlations' combustion): the gas exchange hardly depends on the
cycle's burn, and the blowdown after EVO is scaled by the fitted pressure at EVO. The trapped
mass and residual fraction come from the same reference run (a model, not a measurement). A
Gaussian prior around the correlations' mean laws (standard deviations `prior`) keeps weakly
observed parameters (m, duration at light load) in place: a maximum a-posteriori fit by
Levenberg-Marquardt with forward-mode Jacobians, vmapped over operating points.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

import jaxengine as je
from fit.data import require, result_and_ops, with_op_axis
from fit.training.progress import as_progress
from fit.wiebe.law import WiebeFit, fraction_angle
from fit.wiebe.speed_problem import SpeedProblem, lm_step_all, model_pressures
from jaxengine.reduced.closed_cycle import angle_tables
from jaxengine.reduced.pressure_crank import throw_tables


class SpeedWiebeFit(eqx.Module):
    """`WiebeFit` from crank speed plus the reconstructed pressure [n_ops, n_cycles, n_cyl, n]
    (Pa, on the data's angle grid, each cylinder's own axis) and the RMS speed residual per
    operating point (rad/s)."""

    fit: WiebeFit
    pressure: jax.Array
    speed_rms: jax.Array
    prior_wiebe: je.Wiebe


@eqx.filter_jit
def _reference_runs(spec, ops, keys, n_cycles, step_deg):
    """The reference simulations, one per operating point (compiled once per shape)."""
    return jax.vmap(
        lambda o, k: je.simulate(
            spec, o, n_cycles=n_cycles, key=k, step_deg=step_deg, output_step_deg=step_deg
        )
    )(ops, keys)


def identify_wiebe_from_speed(
    spec,
    data,
    *,
    ops=None,
    signals=("sensor", "encoder"),
    noise_rad_s=0.02,
    prior=(3.0, 0.15, 0.4, 0.15),
    iterations=8,
    step_deg=0.5,
    key=None,
    progress=False,
):
    """Fit the Wiebe laws of every cycle and cylinder from crank speed alone.

    **Arguments:**
    - `spec`: the engine spec with the identified crank train (`fit.identify_crank`).
    - `data`: a `je.io.Dataset` or a (batch of) `je.SimResult` with `omega` / `encoder_omega`
      (per `signals`) and `crank_angle_deg`; `load_torque` (the dyno's) is used when present.
      `ops` (the operating points) are required, from the dataset or given.
    - `noise_rad_s`: speed noise; `prior`: prior standard deviations of (start deg, log
      duration, m, relative energy) around the correlations' mean law.
    - `iterations`: Levenberg-Marquardt iterations; `step_deg`: integration step (a divisor of
      the data's angle step).
    - `progress`: a `(done, total)` callable told of each iteration (the CLI passes a bar),
      True for a line on stderr, False/None for silence.

    **Returns:** a `SpeedWiebeFit` (`.fit` is a `WiebeFit` [n_ops, n_cycles, n_cyl]).

    !!! example
        ```python
        import jax, jaxengine as je, fit
        spec_fitted = je.presets.get("dmb-i4")   # in practice the spec fit.identify_crank returns
        op = je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.8)
        res = je.simulate(spec_fitted, op, n_cycles=2, key=jax.random.key(0), output_step_deg=0.5)
        sw = fit.identify_wiebe(spec_fitted, res, source="speed", ops=op)
        sw.fit.mfb50_deg, sw.pressure
        ```
    """
    result, ds_ops, _ = result_and_ops(data)
    ops = ds_ops if ops is None else ops
    if ops is None:
        raise ValueError(
            "identify_wiebe(source='speed') needs the operating points: pass ops= "
            "or a dataset with ops"
        )
    fields = {"sensor": "omega", "encoder": "encoder_omega"}
    arrays = require(
        result,
        ["crank_angle_deg"] + [fields[s] for s in signals],
        purpose="identify_wiebe(source='speed')",
    )
    theta = arrays[0][0] if arrays[0].ndim > 1 else arrays[0]
    meas = np.stack([with_op_axis(a, 2) for a in arrays[1:]], -1)  # [O, C, S, n_sig]
    n_ops, n_cyc, s_data = meas.shape[:3]
    step_data = float(theta[1] - theta[0])
    sub = int(round(step_data / step_deg))
    if abs(sub * step_deg - step_data) > 1e-9:
        raise ValueError(f"step_deg={step_deg} must divide the data's angle step {step_data}")
    ops = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n_ops,)), ops)
    key = jax.random.key(0) if key is None else key
    keys = jax.random.split(key, n_ops)
    ref = _reference_runs(spec, ops, keys, n_cyc, step_deg)
    s = int(round(720.0 / step_deg))
    th = np.asarray(ref.crank_angle_deg[0])
    v = spec.valves
    i_ivc = int(np.searchsorted(th, float(v.intake_close_deg) - 720.0 - 1e-9))
    i_evo = int(np.searchsorted(th, float(v.exhaust_open_deg) + 1e-9)) - 1
    th_c = jnp.asarray(th[i_ivc : i_evo + 1])
    vol, dvol, wall, ratio = angle_tables(spec, th_c)
    # blowdown weight: 1 at EVO, 0 at BDC
    i_bdc = int(np.searchsorted(th, 180.0))
    blend = np.zeros(s)
    blend[i_evo:i_bdc] = np.linspace(1.0, 0.0, i_bdc - i_evo)
    blend = jnp.asarray(blend)
    # --- the window on cylinder 1's axis and its tables ---------------------------------------
    firing = np.asarray(spec.geometry.firing_angles_deg)
    shifts = tuple(int(x) for x in np.round(firing / step_deg).astype(int))
    i0 = max(shifts)
    i1 = n_cyc * s - 1
    theta_flat = -360.0 + step_deg * np.arange(i0, i1 + 1)
    lever, lever_rate = throw_tables(spec, jnp.asarray(theta_flat))
    cyc_idx = jnp.asarray(np.arange(i0, i1 + 1) // s)
    mflat = meas.reshape(n_ops, n_cyc * s_data, -1)
    i0d = i0 // sub
    i1d = i1 // sub
    measured = jnp.asarray(mflat[:, i0d : i1d + 1])
    masses = {"sensor": spec.crank.sensor_mass, "encoder": spec.crank.encoder_mass}
    sig_mass = jnp.array([masses[x] for x in signals])
    load_data = getattr(result, "load_torque", None)
    fit_load = load_data is None
    load0 = jnp.asarray(ref.load_torque) if fit_load else jnp.asarray(with_op_axis(load_data, 1))
    # friction per cycle from the spec's FMEP with the reference run's peak pressures
    g = spec.geometry
    fr = spec.friction
    pk = jnp.mean(jnp.max(ref.pressure, -1), -1)  # [O, C]
    pk = jnp.concatenate([pk[:, :1], pk[:, :-1]], 1)
    sp = 2 * g.stroke * ops.speed_rpm / 60
    fmep = (
        fr.constant
        + fr.peak_pressure_factor * pk
        + fr.piston_speed_factor * sp[:, None]
        + fr.piston_speed_squared_factor * sp[:, None] ** 2
    )
    fric = fmep * g.displacement / (4 * math.pi)  # [O, C] per throw
    # --- prior: the correlations' mean law per operating point and cylinder -----------------
    w_ref = ref.wiebe
    mean_c = lambda a: jnp.broadcast_to(jnp.mean(a, 1, keepdims=True), a.shape)
    p_start = mean_c(w_ref.start_deg)
    p_dur = mean_c(w_ref.duration_deg)
    p_m = mean_c(w_ref.m)
    p_e = mean_c(w_ref.energy_j)
    sig = jnp.asarray(prior, float)
    omega_cyc = 4 * math.pi / ref.cycle_duration_s  # [O, C]
    p_im = ops.intake_pressure_bar * 1e5
    t_im = ops.intake_temperature_k
    n_cyl = spec.n_cylinders
    n_l = spec.crank.n_masses
    weight = 1.0 / jnp.broadcast_to(jnp.asarray(noise_rad_s, float), (len(signals),))
    rotor = spec.dynamometer.inertia

    problem = SpeedProblem(
        spec=spec,
        theta=th_c,
        volume=vol,
        dvolume=dvol,
        wall_area=wall,
        motored_ratio=ratio,
        blend=blend,
        lever=lever,
        lever_rate=lever_rate,
        cycle=cyc_idx,
        sig_mass=sig_mass,
        weight=weight,
        prior=sig,
        rotor=jnp.asarray(rotor, float),
        i_ivc=i_ivc,
        i_evo=i_evo,
        shifts=shifts,
        i0=i0,
        i1=i1,
        sub=sub,
        step_deg=float(step_deg),
        fit_load=bool(fit_load),
        x_shape=(n_cyc, n_cyl, 4),
    )
    o_data = (
        ref.pressure,
        ref.trapped_mass,
        ref.residual_fraction,
        omega_cyc,
        p_im,
        t_im,
        p_e,
        p_start,
        jnp.log(p_dur),
        p_m,
    )
    x0 = jnp.stack([p_start, jnp.log(p_dur), p_m, jnp.ones_like(p_start)], -1)
    y0 = {
        "x": x0,
        "twist": jnp.zeros((n_ops, n_l)),
        "domega": jnp.zeros((n_ops, n_l)),
        "load": load0,
    }
    flat0 = jax.vmap(lambda y: ravel_pytree(y)[0])(y0)
    args = (o_data, measured, fric, load0)
    n_rows_all = jax.eval_shape(jax.vmap(problem.residual), flat0, *args).shape[-1]
    dtype = flat0.dtype
    state = (
        flat0,
        jnp.full((n_ops,), 1e-2, dtype),
        jnp.full((n_ops,), jnp.inf, dtype),
        jnp.zeros((n_ops, n_rows_all), dtype),
        jnp.zeros((n_ops, n_rows_all, flat0.shape[-1]), dtype),
    )
    # one compiled step (module level): the first call only linearises at the start
    *state, last_step = lm_step_all(problem, tuple(state), jnp.asarray(True), args)
    report_progress = as_progress(progress, "Wiebe from speed")
    for i in range(iterations):
        *state, last_step = lm_step_all(problem, tuple(state), jnp.asarray(False), args)
        if report_progress:
            report_progress(i + 1, iterations)
    v, lam, cost, r, jac = state
    y = jax.vmap(problem.unravel)(v)
    x = y["x"]
    n_rows = measured.shape[1] * measured.shape[2]
    r_final = r[:, :n_rows]  # the residual at v, carried with the state
    speed_rms = jnp.sqrt(jnp.mean(r_final**2, -1)) / weight.mean()
    energy = p_e * x[..., 3]
    w = je.Wiebe(
        start_deg=x[..., 0],
        duration_deg=jnp.exp(x[..., 1]),
        m=x[..., 2],
        energy_j=energy,
        premixed_fraction=jnp.zeros_like(energy),
    )
    p_fit = model_pressures(problem, o_data, x)[..., ::sub]
    fitw = WiebeFit(
        wiebe=w,
        mfb10_deg=fraction_angle(spec, w, 0.1),
        mfb50_deg=fraction_angle(spec, w, 0.5),
        mfb90_deg=fraction_angle(spec, w, 0.9),
        ivc_pressure_pa=ref.pressure[:, :, :, i_ivc],
        rms_pa=jnp.full(energy.shape, jnp.nan),
        converged=jnp.broadcast_to(
            (last_step < 1e-2)[:, None, None] & jnp.isfinite(cost)[:, None, None], energy.shape
        ),
        iterations=int(iterations),
    )
    prior_w = je.Wiebe(start_deg=p_start, duration_deg=p_dur, m=p_m, energy_j=p_e)
    return SpeedWiebeFit(fit=fitw, pressure=p_fit, speed_rms=speed_rms, prior_wiebe=prior_w)


def observed_mask(spec, n_cycles, step_deg=1.0, margin_deg=(30.0, 90.0)):
    """[n_cycles, n_cyl] True where a combustion (own -30..+90 deg) lies inside the speed
    window the fit can see (cylinder 1's axis from the last cylinder's first TDC - 360 to the
    record's end)."""
    firing = np.asarray(spec.geometry.firing_angles_deg)
    lo = float(firing.max())  # flat degrees from -360 of cycle 0
    hi = n_cycles * 720.0 - step_deg
    tdc = np.arange(n_cycles)[:, None] * 720.0 + firing[None, :] + 360.0
    return (tdc - margin_deg[0] >= lo) & (tdc + margin_deg[1] <= hi)


def pressure_errors(p_fit, p_true, crank_angle_deg):
    """R2 over each trace, pmax error (%), Ploc error (deg) per [..., n] trace pair."""
    p_fit = np.asarray(p_fit)
    p_true = np.asarray(p_true)
    th = np.asarray(crank_angle_deg)
    ss_res = np.sum((p_fit - p_true) ** 2, -1)
    ss_tot = np.sum((p_true - p_true.mean(-1, keepdims=True)) ** 2, -1)
    r2 = 1 - ss_res / ss_tot
    pmax_err = (p_fit.max(-1) / p_true.max(-1) - 1) * 100
    ploc_err = th[p_fit.argmax(-1)] - th[p_true.argmax(-1)]
    return r2, pmax_err, ploc_err
