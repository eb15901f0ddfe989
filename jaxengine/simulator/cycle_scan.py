"""The cycle scan: every warm-up and recorded cycle of one operating point under one `jax.jit`.

Each cycle integrates the engine state over 720 deg, then updates what carries to the next cycle
(dynamometer load, friction, residual gas, the combustion law) and its result code.
"""

import math
from typing import NamedTuple

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.random as jr

from jaxengine.numerics import DEG
from jaxengine.physics import thermo
from jaxengine.physics.combustion import burn_end_deg, nominal_wiebe, perturb
from jaxengine.physics.crank import mass_to_throws, mean_inertia
from jaxengine.simulator.assemble import assemble_result
from jaxengine.simulator.conditions import (
    initial_state,
    kinetic_potential,
    operating_conditions,
    recorded_states,
    reset_integrals,
)
from jaxengine.simulator.cycle_hook import CycleRecord
from jaxengine.simulator.dynamics import CycleInputs, Flags, angle_terms, vector_field
from jaxengine.simulator.result import CycleEnergy
from jaxengine.simulator.solvers import DiffraxReference, LinearlyImplicitTrapezoid


class SimOptions(NamedTuple):
    """The options of `simulate` that fix shapes and code paths (static under jit)."""

    n_cycles: int
    warmup_cycles: int
    step_deg: float
    output_step_deg: float
    flags: Flags
    prescribed: bool
    throw: bool


@eqx.filter_jit
def scan_cycles(
    spec, op, key, wiebe_override, misfire_pattern, schedule, solver, static: SimOptions, hook=None
):
    """Warm-up, then `static.n_cycles` recorded cycles (plus one that completes the later
    cylinders' own windows); returns the assembled `SimResult`, and with a `hook`
    (`jaxengine.simulator.cycle_hook`) also its per-cycle outputs [n_cycles + 1, ...]."""
    n_cyl = spec.n_cylinders
    flags = static.flags
    n_steps = int(round(720.0 / static.step_deg))
    n_sub = int(round(static.output_step_deg / static.step_deg))
    n_out = n_steps // n_sub
    h = static.step_deg * DEG
    theta_steps = -360.0 + static.step_deg * jnp.arange(n_steps + 1)
    table = jax.vmap(angle_terms, in_axes=(None, 0))(spec, theta_steps)
    ang_start = jax.tree_util.tree_map(
        lambda t: t[:-1].reshape((n_out, n_sub) + t.shape[1:]), table
    )
    ang_end = jax.tree_util.tree_map(lambda t: t[1:].reshape((n_out, n_sub) + t.shape[1:]), table)
    ang_first = jax.tree_util.tree_map(lambda t: t[0], table)
    volume_out = ang_start.volume[:, 0]  # [n_out, n_cyl] on cylinder 1's axis
    dvolume_out = ang_start.dvolume[:, 0]
    spec = lane_spec(spec, op)  # after the tables: they stay unbatched
    cond = cond_warm = operating_conditions(spec, op)
    ref = spec.crank.load_mass
    inertia_total = jnp.sum(mean_inertia(spec)) + spec.dynamometer.inertia
    big_inertia = 1e6 * inertia_total
    evo = spec.valves.exhaust_open_deg
    fric = spec.friction
    g = spec.geometry
    # sample on cylinder 1's axis where each cylinder's own angle is -90 deg (closed, unburned)
    capture = jnp.round(
        jnp.mod(g.firing_angles_deg - 90.0 + 360.0, 720.0) / static.output_step_deg
    ).astype(jnp.int32)

    # What reverse mode stores per step is the solver's choice (its `adjoint`).
    step = solver.step if isinstance(solver, LinearlyImplicitTrapezoid) else None

    def integrate_cycle(y, cyc, cond):
        if isinstance(solver, DiffraxReference):
            term = dfx.ODETerm(
                lambda t, yy, args: vector_field(
                    spec, flags, cond, cyc, angle_terms(spec, t / DEG), yy
                )
            )
            ts = (-360.0 + static.output_step_deg * jnp.arange(n_out + 1)) * DEG
            sol = dfx.diffeqsolve(
                term,
                solver.solver,
                ts[0],
                ts[-1],
                h,
                y,
                saveat=dfx.SaveAt(ts=ts),
                stepsize_controller=dfx.PIDController(rtol=solver.rtol, atol=solver.atol),
                max_steps=solver.max_steps,
                throw=False,
            )
            ys = sol.ys
            recs = recorded_states(jax.tree_util.tree_map(lambda t: t[:-1], ys))
            return jax.tree_util.tree_map(lambda t: t[-1], ys), recs

        def output_interval(yy, angs):
            assert step is not None  # every solver but the diffrax reference steps fixed
            a0, a1 = angs
            rec = recorded_states(yy)
            for s in range(n_sub):
                yy = step(
                    spec,
                    flags,
                    cond,
                    cyc,
                    jax.tree_util.tree_map(lambda t: t[s], a0),
                    jax.tree_util.tree_map(lambda t: t[s], a1),
                    yy,
                    h,
                )
            return yy, rec

        return jax.lax.scan(output_interval, y, (ang_start, ang_end))

    def cycle(carry, x):
        y, w_prev, load_torque, feedforward, friction_torque, residual, result, hooked = carry
        cycle_keys, perturbed, dyno_inertia, override, pattern, op_k = x
        if op_k is None:
            op_k, cond = op, cond_warm
        else:
            cond = operating_conditions(spec, op_k)
        if hook is not None:
            op_k = hook.actuate(op_k, hooked)  # timing only: the conditions stay
        fresh_energy = jnp.ones((n_cyl,))
        w_nom = per_cylinder(nominal_wiebe(spec, op_k, residual, fresh_energy), n_cyl)
        if override is not None:
            w_cur = override
        else:
            w_rand = jax.vmap(lambda w, k: perturb(w, spec, op_k.misfire_rate, k))(
                w_nom, cycle_keys
            )
            w_cur = jax.tree_util.tree_map(lambda a, b: jnp.where(perturbed, a, b), w_rand, w_nom)
        if pattern is not None:
            w_cur = eqx.tree_at(
                lambda t: t.burn_limit, w_cur, jnp.minimum(w_cur.burn_limit, pattern)
            )
        if hook is not None:
            w_cur = hook.combustion(w_cur, hooked)
        # The hazard stops at EVO, at the burn limit, or at u = 1.5 where 1 - x_b = 1e-10: past
        # that it only grows (a (m+1) u^m / duration) and would make the step unstable.
        end_prev = jnp.minimum(
            jnp.minimum(evo, burn_end_deg(w_prev, spec.combustion.wiebe_a)),
            w_prev.start_deg + 1.5 * w_prev.duration_deg,
        )
        end_cur = jnp.minimum(
            jnp.minimum(evo, burn_end_deg(w_cur, spec.combustion.wiebe_a)),
            w_cur.start_deg + 1.5 * w_cur.duration_deg,
        )
        cyc = CycleInputs(
            w_prev, w_cur, end_prev, end_cur, friction_torque, load_torque, dyno_inertia
        )
        y0 = reset_integrals(y)
        y1, recs = integrate_cycle(y0, cyc, cond)
        mass, temp, bfrac, twist, omega, time = recs
        # --- per-cycle bookkeeping --------------------------------------------------------
        r_gas = thermo.gas_constant(spec.gas, bfrac)
        twist_c = mass_to_throws(spec, twist)
        pressure = mass * r_gas * temp / (volume_out + dvolume_out * twist_c)
        pmax_mean = jnp.mean(jnp.max(pressure, axis=0))
        residual_new = bfrac[capture, jnp.arange(n_cyl)]
        duration = y1.crank.time
        omega_mean = 4 * math.pi / duration
        omega_start = y0.crank.omega[ref]
        omega_end = y1.crank.omega[ref]
        # End-of-cycle speed that makes the next cycle's mean the set-point: the set-point plus
        # the ripple offset of this cycle, with its linear trend removed (else period-2 hunting).
        target = cond.omega_set + 0.5 * (omega_start + omega_end) - omega_mean
        net_work = y1.crank.gas_work - y1.crank.friction_work - y1.crank.damper_work
        dyno = spec.dynamometer
        # While the speed is held (warm-up), the feed-forward is that cycle's work itself.
        weight = jnp.where(
            (feedforward == 0.0) | (dyno_inertia >= big_inertia), 1.0, dyno.smoothing
        )
        feedforward_new = feedforward + weight * (net_work / (4 * math.pi) - feedforward)
        load_new = feedforward_new - dyno.gain * 0.5 * inertia_total * (
            target**2 - omega_end**2
        ) / (4 * math.pi)
        fmep = (
            fric.constant
            + fric.peak_pressure_factor * pmax_mean
            + fric.piston_speed_factor * cond.piston_speed
            + fric.piston_speed_squared_factor * cond.piston_speed**2
        )
        friction_new = jnp.full((n_cyl,), fmep * g.displacement / (4 * math.pi))
        finite = jnp.all(
            jnp.array([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree_util.tree_leaves(y1)])
        )
        positive = (jnp.min(mass) > 0) & (jnp.min(temp) > 0)
        stalled = jnp.min(omega[:, ref]) < 0.1 * cond.omega_set
        code = jnp.where(~finite, 1, jnp.where(~positive, 2, jnp.where(stalled, 3, 0)))
        result = jnp.maximum(result, code)
        # energy bookkeeping (closure checks)
        u0 = thermo.internal_energy(
            spec.gas, y0.cylinders.temperature, y0.cylinders.burned_fraction
        )
        u1 = thermo.internal_energy(
            spec.gas, y1.cylinders.temperature, y1.cylinders.burned_fraction
        )
        ke0, pe0 = kinetic_potential(spec, cond, cyc, ang_first, y0)
        ke1, pe1 = kinetic_potential(spec, cond, cyc, ang_first, y1)
        c1 = y1.cylinders
        lhv = spec.combustion.efficiency * spec.combustion.lower_heating_value
        fuel = (
            c1.heat_released / lhv
            if spec.combustion.kind == "ci" and flags.combustion
            else jnp.zeros_like(c1.mass)
        )
        energy = CycleEnergy(
            heat_released=c1.heat_released,
            work=c1.work,
            wall_heat=c1.wall_heat,
            enthalpy_in=c1.enthalpy_in,
            enthalpy_out=c1.enthalpy_out,
            mass_in=c1.mass_in,
            mass_out=c1.mass_out,
            internal_energy_start=y0.cylinders.mass * u0,
            internal_energy_end=c1.mass * u1,
            mass_start=y0.cylinders.mass,
            mass_end=c1.mass,
            fuel_injected=fuel,
            gas_work=y1.crank.gas_work,
            friction_work=y1.crank.friction_work,
            load_work=y1.crank.load_work,
            damper_work=y1.crank.damper_work,
            kinetic_start=ke0,
            kinetic_end=ke1,
            potential_start=pe0,
            potential_end=pe1,
            gas_work_abs=y1.crank.gas_work_abs,
        )
        hook_out = None
        if hook is not None:
            record = CycleRecord(pressure, omega, time, w_cur, op_k, duration, c1.work)
            hooked, hook_out = hook.update(hooked, record, perturbed)
        new_carry = (
            y1, w_cur, load_new, feedforward_new, friction_new, residual_new, result, hooked
        )  # fmt: skip
        return new_carry, (recs, w_cur, load_torque, duration, energy, cond.fresh_heat, hook_out)

    # --- draws: one key per (own cycle, cylinder), from (key, cycle index) -----------------
    n_rec = static.n_cycles + 1  # one extra cycle completes the later cylinders' own windows
    keys_rec = jax.vmap(lambda i: jr.split(jr.fold_in(key, i), n_cyl))(jnp.arange(n_rec))
    keys_warm = jnp.broadcast_to(keys_rec[0], (static.warmup_cycles,) + keys_rec.shape[1:])

    def stack_override(src, n, fill_index):
        if src is None:
            return None
        idx = jnp.clip(jnp.arange(n) + fill_index, 0, static.n_cycles - 1)
        return jax.tree_util.tree_map(lambda t: t[idx], src)

    y_init = initial_state(spec, op, cond, ang_first, static)
    w_init = per_cylinder(
        nominal_wiebe(spec, op, jnp.full((n_cyl,), 0.08), jnp.ones((n_cyl,))), n_cyl
    )
    if wiebe_override is not None:
        w_init = jax.tree_util.tree_map(lambda t: t[0], wiebe_override)
    carry = (
        y_init,
        w_init,
        jnp.zeros(()),
        jnp.zeros(()),
        jnp.zeros((n_cyl,)),
        jnp.full((n_cyl,), 0.08),
        jnp.zeros((), jnp.int32),
        None if hook is None else hook.init(spec, op, n_out),
    )
    # All warm-up cycles but the last hold the speed (the gas exchange settles and the
    # controller learns the load); the last runs on the dynamometer to settle the crank train.
    last = static.warmup_cycles - 1
    rotor = big_inertia if static.prescribed else spec.dynamometer.inertia
    warm_dyno = jnp.where(
        (jnp.arange(static.warmup_cycles) < last) | (last == 0), big_inertia, rotor
    )
    x_warm = (
        keys_warm,
        jnp.zeros((static.warmup_cycles,), bool),
        warm_dyno,
        stack_override(wiebe_override, static.warmup_cycles, -static.warmup_cycles),
        None if misfire_pattern is None else jnp.ones((static.warmup_cycles, n_cyl)),
        None,
    )
    # Reverse mode keeps one cycle's states at a time: each cycle is recomputed on the way
    # back (jax.checkpoint), so memory grows with the cycle count, not the step count.
    cycle = jax.checkpoint(cycle)
    carry, _ = jax.lax.scan(lambda c, x: (cycle(c, x)[0], None), carry, x_warm)
    pattern_rec = None
    if misfire_pattern is not None:
        pattern_rec = misfire_pattern[jnp.clip(jnp.arange(n_rec), 0, static.n_cycles - 1)]
    x_rec = (
        keys_rec,
        jnp.ones((n_rec,), bool),
        jnp.full((n_rec,), rotor),
        stack_override(wiebe_override, n_rec, 0),
        pattern_rec,
        None
        if schedule is None
        else jax.tree_util.tree_map(
            lambda t: t[jnp.clip(jnp.arange(n_rec), 0, static.n_cycles - 1)], schedule
        ),
    )
    carry, scanned = jax.lax.scan(cycle, carry, x_rec)
    res = assemble_result(spec, static, scanned[:-1], carry[-2], volume_out, dvolume_out, n_out)
    return res if hook is None else (res, scanned[-1])


def lane_spec(spec, op):
    """The spec's arrays given the batch axis of the operating point (plus zero times the speed).

    Under `vmap`, reverse mode then accumulates each spec cotangent per lane inside the step
    scan and sums over the batch once at the end, instead of a cross-lane reduction of every
    spec array at every step. Values (and results) are unchanged; the angle tables are built
    from the spec before this, so they stay unbatched.
    """
    zero = 0.0 * op.speed_rpm
    return jax.tree_util.tree_map(
        lambda x: x + zero.astype(x.dtype) if eqx.is_inexact_array(x) else x, spec
    )


def per_cylinder(w, n_cyl):
    """A combustion law with every field broadcast to [n_cyl]."""
    return jax.tree_util.tree_map(lambda t: jnp.broadcast_to(t, (n_cyl,)), w)
