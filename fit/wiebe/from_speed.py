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

import jaxengine as je
from fit.data import require, result_and_ops, with_op_axis
from fit.training.progress import as_progress
from fit.wiebe.law import WiebeFit, fraction_angle
from jaxengine.reduced.closed_cycle import ClosedCycle, angle_tables, pressure_trace
from jaxengine.reduced.pressure_crank import simulate_crank, throw_tables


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


def _own_to_flat(p_own, shifts, i0, i1):
    """[n_cyc, n_cyl, S] own axes -> [i1 - i0 + 1, n_cyl] on cylinder 1's axis (static shifts)."""
    n_cyc, n_cyl, s = p_own.shape
    cols = []
    for c in range(n_cyl):
        flat = p_own[:, c].reshape(-1)
        start = i0 - shifts[c]
        cols.append(jax.lax.dynamic_slice_in_dim(flat, start, i1 - i0 + 1))
    return jnp.stack(cols, -1)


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

    def model_pressure(o_data, x):
        """Own-axis pressure [n_cyc, n_cyl, s] of one operating point from parameters x."""
        p_ref, mass, resid, om, pim, tim, e_ref = o_data[:7]
        p_ivc = p_ref[:, :, i_ivc]

        def trace(xi, m_i, r_i, om_i, p0):
            cyc = ClosedCycle(
                theta=th_c,
                volume=vol,
                dvolume=dvol,
                wall_area=wall,
                motored_ratio=ratio,
                mass=m_i,
                residual=r_i,
                omega=om_i,
                intake_pressure=pim,
                intake_temperature=tim,
                twist=jnp.zeros_like(th_c),
                substeps=1,
            )
            prm = jnp.stack([xi[0], jnp.exp(xi[1]), xi[2], xi[3], 0.0 * xi[0]])
            return pressure_trace(spec, cyc, prm, p0)

        om_b = jnp.broadcast_to(om[:, None], mass.shape)
        energy = e_ref * x[..., 3]
        xx = jnp.stack([x[..., 0], x[..., 1], x[..., 2], energy], -1)
        closed = jax.vmap(jax.vmap(trace))(xx, mass, resid, om_b, p_ivc)
        ratio_evo = closed[..., -1] / p_ref[:, :, i_evo]
        p = p_ref * (1 + blend * (ratio_evo[..., None] - 1))
        return p.at[:, :, i_ivc : i_evo + 1].set(closed)

    def residual(y, o_data, meas_o, fric_o, load_o):
        p_own = model_pressure(o_data, y["x"])
        p_flat = _own_to_flat(p_own, shifts, i0, i1)
        fr_steps = jnp.repeat(fric_o[cyc_idx[:-1]][:, None], n_cyl, 1)
        case = _Case(
            lever=lever,
            lever_rate=lever_rate,
            pressure=p_flat,
            friction=fr_steps,
            cycle=cyc_idx,
            rotor=rotor,
            step_deg=step_deg,
        )
        ref_m = spec.crank.load_mass
        twist0 = 1e-4 * y["twist"] * (jnp.arange(n_l) != ref_m)
        omega0 = meas_o[0, 0] + y["domega"]
        load = y["load"] if fit_load else load_o
        omegas = simulate_crank(spec.crank, spec, case, twist0, omega0, load)
        r_speed = ((omegas[::sub][:, sig_mass] - meas_o) * weight).reshape(-1)
        x = y["x"]
        pri = jnp.stack(
            [
                (x[..., 0] - o_data[7]) / sig[0],
                (x[..., 1] - o_data[8]) / sig[1],
                (x[..., 2] - o_data[9]) / sig[2],
                (x[..., 3] - 1.0) / sig[3],
            ],
            -1,
        )
        return jnp.concatenate([r_speed, pri.reshape(-1)])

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
    from jax.flatten_util import ravel_pytree

    y_one = jax.tree.map(lambda a: a[0], y0)
    _, unravel = ravel_pytree(y_one)
    flat0 = jax.vmap(lambda y: ravel_pytree(y)[0])(y0)
    args = (o_data, measured, fric, load0)

    def r_flat(v, od, mo, fo, lo):
        return residual(unravel(v), od, mo, fo, lo)

    def linearised(v, od, mo, fo, lo):
        """(residual, Jacobian) at v from one forward-mode pass (the residual is its primal)."""
        jac, r = jax.jacfwd(lambda u: (r_flat(u, od, mo, fo, lo),) * 2, has_aux=True)(v)
        return r, jac

    def lm_step(v, lam, cost, r, jac, first, od, mo, fo, lo):
        # r and jac at v come with the state, formed when v was tried: one forward pass with
        # its tangents per step, not that plus two more passes. `first`: linearise at v only
        # (the same compiled step starts the state)
        jtj = jac.T @ jac
        d = jnp.diag(jtj) + 1e-9
        step = -jnp.linalg.solve(jtj + lam * jnp.diag(d), jac.T @ r)
        step = jnp.where(first, 0.0, step)
        new = v + step
        r_new, jac_new = linearised(new, od, mo, fo, lo)
        c_new = jnp.sum(r_new**2)
        better = first | (jnp.isfinite(c_new) & (c_new < cost))
        keep = lambda a, b: jnp.where(better, a, b)
        return (
            keep(new, v),
            jnp.where(first, lam, jnp.where(better, lam * 0.3, lam * 10.0)),
            keep(c_new, cost),
            keep(r_new, r),
            keep(jac_new, jac),
            jnp.where(first, jnp.inf, jnp.max(jnp.abs(step))),
        )

    # jitted once around the vmap: compiled at the first call, not batched anew at each
    step_all = eqx.filter_jit(jax.vmap(lm_step, in_axes=(0, 0, 0, 0, 0, None, 0, 0, 0, 0)))
    n_rows_all = jax.eval_shape(jax.vmap(r_flat), flat0, *args).shape[-1]
    zeros = jnp.zeros((n_ops, n_rows_all))
    state = (flat0, jnp.full((n_ops,), 1e-2), jnp.full((n_ops,), jnp.inf), zeros)
    state += (jnp.zeros((n_ops, n_rows_all, flat0.shape[-1])),)
    v, lam, cost, r, jac, last_step = step_all(*state, jnp.asarray(True), *args)
    report_progress = as_progress(progress, "Wiebe from speed")
    for i in range(iterations):
        v, lam, cost, r, jac, last_step = step_all(v, lam, cost, r, jac, jnp.asarray(False), *args)
        if report_progress:
            report_progress(i + 1, iterations)
    y = jax.vmap(unravel)(v)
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
    p_fit = jax.vmap(model_pressure)(o_data, x)[..., ::sub]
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


class _Case(eqx.Module):
    lever: jax.Array
    lever_rate: jax.Array
    pressure: jax.Array
    friction: jax.Array
    cycle: jax.Array
    rotor: jax.Array
    step_deg: float = eqx.field(static=True)

    @property
    def substeps(self):
        return 1

    @property
    def pressure_stage(self):
        """Stage-2 pressure of each step: the next modelled sample (`simulate_crank` reads it;
        the measured-pressure fit rebuilds the simulator's predictor instead)."""
        return self.pressure[1:]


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
