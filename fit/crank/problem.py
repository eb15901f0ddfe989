"""The crank fit's least-squares problem: parameters -> crank trains -> weighted speed residuals.

The unknowns are a pytree: `z` (the 3 N_L - 2 bounded log-parameters of the train) and, per
operating point, the nuisance parameters (initial twists `twist` and speeds `domega` of the
masses, one load torque per cycle `load`, optionally a per-cycle friction correction
`friction`). The residual's forward-mode derivative uses the block structure: each operating
point depends on the train and on its own nuisance only.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxengine.reduced.pressure_crank import simulate_crank


class CrankProblem(eqx.Module):
    """Maps the unconstrained parameter pytree to crank trains and residuals."""

    spec: object
    log0: jax.Array
    bound: float = eqx.field(static=True)
    masses: tuple = eqx.field(static=True)

    def crank(self, z):
        n = self.spec.crank.n_masses
        logp = self.log0 + self.bound * jnp.tanh(z / self.bound)
        p = jnp.exp(logp)
        return eqx.tree_at(
            lambda c: (c.inertia, c.stiffness, c.damping),
            self.spec.crank,
            (p[:n], p[n : 2 * n - 1], p[2 * n - 1 :]),
        )

    def residual_one(self, crank, case, twist, domega, omega_start, load, friction=None):
        ref = self.spec.crank.load_mass
        twist0 = 1e-4 * twist * (jnp.arange(twist.shape[0]) != ref)
        omega0 = omega_start + domega
        if friction is not None:  # per-cycle correction (N m per throw) of the FMEP estimate
            case = eqx.tree_at(
                lambda c: c.friction, case, case.friction + friction[case.cycle[:-1]][:, None]
            )
        omegas = simulate_crank(crank, self.spec, case, twist0, omega0, load)
        model = omegas[:: case.substeps][:, jnp.array(self.masses)]
        return (model - case.measured) * case.weight

    def residual_plain(self, y, args):
        """The weighted residual [n_ops, n_meas, n_signals] (plain autodiff: reverse mode)."""
        cases, omega_start = args
        crank = self.crank(y["z"])
        return jax.vmap(self.residual_one, in_axes=(None, 0, 0, 0, 0, 0, 0))(
            crank, cases, y["twist"], y["domega"], omega_start, y["load"], y.get("friction")
        )

    def residual(self, y, args):
        """The weighted residual, with a forward-mode derivative that uses the block structure:
        operating point o depends on the crank parameters and on its own nuisance only, so its
        Jacobian takes 3 N_L - 2 + 2 N_L + 2 n_cycles tangents (load and friction per cycle), not
        all the unknowns' (the optimistix LM linearises once per step and then only multiplies)."""
        return _residual_block(self, y, args)

    def block_jacobian(self, y, args):
        """(dr/dz [n_ops, rows, P], dr/d(own nuisance) [n_ops, rows, 2 N_L + (2) n_cycles])."""
        _, jz, jn = self.block_linearisation(y, args)
        return jz, jn

    def block_linearisation(self, y, args):
        """(the residual as `residual_plain`, dr/dz, dr/d(own nuisance)) from one forward pass
        per operating point: the residual is the pass's primal, not evaluated again."""
        cases, omega_start = args

        def one(case, twist, domega, om, load, friction):
            n, k = twist.shape[0], load.shape[0]

            def res(z, nz):
                fr = None if friction is None else nz[2 * n + k :]
                r = self.residual_one(
                    self.crank(z), case, nz[:n], nz[n : 2 * n], om, nz[2 * n : 2 * n + k], fr
                )
                return r.reshape(-1), r

            nz = _nuisance_one(twist, domega, load, friction)
            (jz, jn), r = jax.jacfwd(res, argnums=(0, 1), has_aux=True)(y["z"], nz)
            return r, jz, jn

        return jax.vmap(one)(
            cases, y["twist"], y["domega"], omega_start, y["load"], y.get("friction")
        )


def _nuisance_one(twist, domega, load, friction):
    """One operating point's nuisance unknowns as one vector (the block Jacobian's order)."""
    parts = [twist, domega, load] + ([] if friction is None else [friction])
    return jnp.concatenate(parts, -1)


@eqx.filter_custom_jvp
def _residual_block(problem, y, args):
    return problem.residual_plain(y, args)


@_residual_block.def_jvp
def _residual_block_jvp(primals, tangents):
    # only y carries a tangent (the data and the problem's constants are not differentiated)
    problem, y, args = primals
    t = tangents[1]
    t = jax.tree_util.tree_map(
        lambda a, b: jnp.zeros_like(b) if a is None else a,
        {k: None for k in y} if t is None else t,
        y,
        is_leaf=lambda a: a is None,
    )
    r, jz, jn = problem.block_linearisation(y, args)
    tn = _nuisance_one(t["twist"], t["domega"], t["load"], t.get("friction"))
    dr = jnp.einsum("orp,p->or", jz, t["z"]) + jnp.einsum("orq,oq->or", jn, tn)
    return r, dr.reshape(r.shape)


class ScaledProblem(eqx.Module):
    """Residual as a function of the scaled unknowns u: y = y0 + u * scale (leaf by leaf)."""

    problem: CrankProblem
    y0: dict
    scale: dict
    plain: bool = eqx.field(static=True, default=False)  # reverse mode (optax): plain autodiff

    def unscale(self, u):
        return jax.tree_util.tree_map(lambda a, b, c: a + b * c, self.y0, u, self.scale)

    def __call__(self, u, args):
        y = self.unscale(u)
        return (
            self.problem.residual_plain(y, args) if self.plain else self.problem.residual(y, args)
        )


@eqx.filter_jit
def linearisation(problem, y, args):
    """(flat weighted residual [rows], d residual / d y [rows, unknowns]) of a `CrankProblem`
    at the pytree `y`, one block linearisation; columns in `ravel_pytree(y)` order.

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je
        from fit.crank import CrankProblem, crank_cases
        from fit.crank.problem import linearisation
        spec = je.presets.get("dmb-i4")
        res = je.simulate(spec, je.OperatingPoint(speed_rpm=2000.0), n_cycles=2,
                          key=jax.random.key(0), output_step_deg=2.0)
        cases, init = crank_cases(spec, res)
        c = spec.crank
        log0 = jnp.log(jnp.concatenate([c.inertia, c.stiffness, c.damping]))
        problem = CrankProblem(spec, log0, 3.0, init["masses"])
        y = {"z": jnp.zeros(16), "twist": jnp.zeros((1, 6)), "domega": jnp.zeros((1, 6)),
             "load": jnp.asarray(init["load"], float)}
        r, jac = linearisation(problem, y, (cases, jnp.asarray(init["omega"], float)))
        # jac.shape == (r.size, 30)
        ```
    """

    def both(yy):
        r = problem.residual(yy, args).reshape(-1)
        return r, r

    jac, r = jax.jacfwd(both, has_aux=True)(y)
    leaves = jax.tree_util.tree_leaves(jac)
    return r, jnp.concatenate([leaf.reshape(leaf.shape[0], -1) for leaf in leaves], 1)
