"""The Wiebe-from-speed fit's least-squares problem and its Levenberg-Marquardt step.

`SpeedProblem` holds one fit's tables (the closed-cycle angle tables, the throws' levers, the
blowdown weights, the signal weights and prior widths) as pytree fields and its window indices
as static fields, so the step below is one module-level compiled program: a repeat fit with the
same shapes (operating points, cycles, angle step) reuses it instead of compiling anew.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxengine.reduced.closed_cycle import ClosedCycle, pressure_trace
from jaxengine.reduced.pressure_crank import simulate_crank


def _own_to_flat(p_own, shifts, i0, i1):
    """[n_cyc, n_cyl, S] own axes -> [i1 - i0 + 1, n_cyl] on cylinder 1's axis (static shifts)."""
    n_cyl = p_own.shape[1]
    cols = []
    for c in range(n_cyl):
        flat = p_own[:, c].reshape(-1)
        start = i0 - shifts[c]
        cols.append(jax.lax.dynamic_slice_in_dim(flat, start, i1 - i0 + 1))
    return jnp.stack(cols, -1)


class SpeedCase(eqx.Module):
    """One operating point's crank-train input on cylinder 1's axis (what `simulate_crank`
    reads): levers, modelled pressures, friction per throw, cycle index of each sample."""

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


class SpeedProblem(eqx.Module):
    """Wiebe laws of one operating point -> pressures -> crank train -> weighted residuals.

    The unknowns of one operating point are one flat vector (the order of
    `jax.flatten_util.ravel_pytree` of {"domega", "load", "twist", "x"}): "x" [n_cyc, n_cyl, 4]
    (start deg, log duration, m, energy / reference energy), initial twists and speed offsets
    of the masses [N_L] and one load torque per cycle (N m)."""

    spec: object
    theta: jax.Array  # closed-window angles IVC..EVO (deg)
    volume: jax.Array
    dvolume: jax.Array
    wall_area: jax.Array
    motored_ratio: jax.Array
    blend: jax.Array  # blowdown weight [S]: 1 at EVO, 0 at BDC
    lever: jax.Array
    lever_rate: jax.Array
    cycle: jax.Array
    sig_mass: jax.Array
    weight: jax.Array  # 1 / noise per signal (s/rad)
    prior: jax.Array  # prior standard deviations [4]
    rotor: jax.Array
    i_ivc: int = eqx.field(static=True)
    i_evo: int = eqx.field(static=True)
    shifts: tuple = eqx.field(static=True)
    i0: int = eqx.field(static=True)
    i1: int = eqx.field(static=True)
    sub: int = eqx.field(static=True)
    step_deg: float = eqx.field(static=True)
    fit_load: bool = eqx.field(static=True)
    x_shape: tuple = eqx.field(static=True)  # (n_cyc, n_cyl, 4)

    def unravel(self, v):
        """Flat unknowns -> {"domega", "load", "twist", "x"} (ravel_pytree order)."""
        n_l = self.spec.crank.n_masses
        n_cyc = self.x_shape[0]
        return {
            "domega": v[:n_l],
            "load": v[n_l : n_l + n_cyc],
            "twist": v[n_l + n_cyc : 2 * n_l + n_cyc],
            "x": v[2 * n_l + n_cyc :].reshape(self.x_shape),
        }

    def model_pressure(self, o_data, x):
        """Own-axis pressure [n_cyc, n_cyl, S] of one operating point from parameters x."""
        p_ref, mass, resid, om, pim, tim, e_ref = o_data[:7]
        p_ivc = p_ref[:, :, self.i_ivc]

        def trace(xi, m_i, r_i, om_i, p0):
            cyc = ClosedCycle(
                theta=self.theta,
                volume=self.volume,
                dvolume=self.dvolume,
                wall_area=self.wall_area,
                motored_ratio=self.motored_ratio,
                mass=m_i,
                residual=r_i,
                omega=om_i,
                intake_pressure=pim,
                intake_temperature=tim,
                twist=jnp.zeros_like(self.theta),
                substeps=1,
            )
            prm = jnp.stack([xi[0], jnp.exp(xi[1]), xi[2], xi[3], 0.0 * xi[0]])
            return pressure_trace(self.spec, cyc, prm, p0)

        om_b = jnp.broadcast_to(om[:, None], mass.shape)
        energy = e_ref * x[..., 3]
        xx = jnp.stack([x[..., 0], x[..., 1], x[..., 2], energy], -1)
        closed = jax.vmap(jax.vmap(trace))(xx, mass, resid, om_b, p_ivc)
        ratio_evo = closed[..., -1] / p_ref[:, :, self.i_evo]
        p = p_ref * (1 + self.blend * (ratio_evo[..., None] - 1))
        return p.at[:, :, self.i_ivc : self.i_evo + 1].set(closed)

    def residual(self, v, o_data, meas_o, fric_o, load_o):
        """Weighted speed residuals of all samples and signals, then the prior's terms."""
        spec = self.spec
        y = self.unravel(v)
        n_cyl = spec.n_cylinders
        n_l = spec.crank.n_masses
        p_own = self.model_pressure(o_data, y["x"])
        p_flat = _own_to_flat(p_own, self.shifts, self.i0, self.i1)
        fr_steps = jnp.repeat(fric_o[self.cycle[:-1]][:, None], n_cyl, 1)
        case = SpeedCase(
            lever=self.lever,
            lever_rate=self.lever_rate,
            pressure=p_flat,
            friction=fr_steps,
            cycle=self.cycle,
            rotor=self.rotor,
            step_deg=self.step_deg,
        )
        ref_m = spec.crank.load_mass
        twist0 = 1e-4 * y["twist"] * (jnp.arange(n_l) != ref_m)
        omega0 = meas_o[0, 0] + y["domega"]
        load = y["load"] if self.fit_load else load_o
        omegas = simulate_crank(spec.crank, spec, case, twist0, omega0, load)
        r_speed = ((omegas[:: self.sub][:, self.sig_mass] - meas_o) * self.weight).reshape(-1)
        x = y["x"]
        sig = self.prior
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

    def linearised(self, v, *args):
        """(residual, Jacobian) at v from one forward-mode pass (the residual is its primal)."""
        jac, r = jax.jacfwd(lambda u: (self.residual(u, *args),) * 2, has_aux=True)(v)
        return r, jac


def _lm_step(problem, v, lam, cost, r, jac, first, od, mo, fo, lo):
    # r and jac at v come with the state, formed when v was tried: one forward pass with its
    # tangents per step, not that plus two more passes. `first`: linearise at v only (the same
    # compiled step starts the state)
    jtj = jac.T @ jac
    d = jnp.diag(jtj) + 1e-9
    step = -jnp.linalg.solve(jtj + lam * jnp.diag(d), jac.T @ r)
    step = jnp.where(first, 0.0, step)
    new = v + step
    r_new, jac_new = problem.linearised(new, od, mo, fo, lo)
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


@eqx.filter_jit
def lm_step_all(problem, state, first, args):
    """One Levenberg-Marquardt step of every operating point (vmapped): `state` is
    (v, lambda, cost, residual, Jacobian) [n_ops, ...], `first` a boolean array (True: only
    linearise at v), `args` the per-point data; returns the new state and the step's max
    change [n_ops]. Compiled once per shape, reused by every fit with those shapes.

    !!! example
        ```python
        import fit.wiebe.speed_problem as sp
        callable(sp.lm_step_all)   # used by fit.identify_wiebe(source="speed")
        ```
    """
    fn = lambda *a: _lm_step(problem, *a)
    return jax.vmap(fn, in_axes=(0, 0, 0, 0, 0, None, 0, 0, 0, 0))(*state, first, *args)


@eqx.filter_jit
def model_pressures(problem, o_data, x):
    """The fitted pressures [n_ops, n_cyc, n_cyl, S] (own axes, the fit's step) from the
    parameters x [n_ops, n_cyc, n_cyl, 4].

    !!! example
        ```python
        import fit.wiebe.speed_problem as sp
        callable(sp.model_pressures)   # used by fit.identify_wiebe(source="speed")
        ```
    """
    return jax.vmap(problem.model_pressure)(o_data, x)
