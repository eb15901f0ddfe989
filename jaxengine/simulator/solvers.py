"""Solvers for one engine cycle: the fast fixed-step default and the adaptive diffrax reference.

The fast solver is a linearly implicit trapezoidal W-method (a 2-stage Rosenbrock-W scheme,
gamma = 1/2, order 2 for any Jacobian approximation):

    W k1 = h f(y_n),    W k2 = h f(y_n + k1) - h J k1,    y_{n+1} = y_n + (k1 + k2) / 2,

with W = I - (h/2) J and J the Jacobian of the *linear torsional* part (springs, dampers,
twist kinematics, current inertias, 1/omega frozen) plus the diagonal gas-exchange stiffness of
each cylinder's mass (pressure equalisation through an open valve, see
`jaxengine.simulator.dynamics`). On the thermodynamic states J = 0 and the scheme is Heun's method;
on the crank train it is the trapezoidal rule, A-stable and free of numerical damping, so the stiff
torsional modes (kHz, docs/formulation.md) neither blow up at 600 rpm nor leak energy. W reduces to
one symmetric tridiagonal solve per stage (`jaxengine.physics.crank.solve_tridiagonal`: one
inverse per step, shared by both stages).
Both stages sit on grid points, so every angle-only quantity is tabulated once per run.
"""

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp

from jaxengine.physics.crank import chain_apply, chain_diagonals, solve_tridiagonal
from jaxengine.simulator.dynamics import crank_inertia, damped_vector_field
from jaxengine.simulator.packed_adjoint import packed_vjp


_ADJOINTS = ("recompute", "store", "packed")


class AbstractEngineSolver(eqx.Module):
    """Base class of the cycle solvers accepted by `je.simulate(..., solver=...)`."""


class LinearlyImplicitTrapezoid(AbstractEngineSolver):
    """Fast fixed-step default (see the module docstring); the step is `simulate(step_deg=)`.

    `adjoint` sets what reverse mode keeps of each step (each cycle is recomputed on the way
    back, so this is per cycle): "recompute" (default) only the state, the backward runs the
    step again first (least memory); "store" every intermediate, the backward only transposes;
    "packed" the linearisation's residuals packed into one array per dtype
    (`jaxengine.simulator.packed_adjoint`; reverse mode only: no `jax.jvp`/`jax.jacfwd`).
    The gradients agree to rounding; benchmarks/gradient_cost.py gives time and memory.

    !!! example
        ```python
        import jax, jaxengine as je
        res = je.simulate(je.presets.get("si-1cyl"), je.OperatingPoint(), n_cycles=2,
                          key=jax.random.key(0), solver=je.LinearlyImplicitTrapezoid())
        ```
    """

    adjoint: str = eqx.field(static=True, default="recompute")

    def __check_init__(self):
        if self.adjoint not in _ADJOINTS:
            raise ValueError(
                f"LinearlyImplicitTrapezoid(adjoint=...) must be one of {_ADJOINTS}, "
                f"got {self.adjoint!r}"
            )

    def step(self, spec, flags, cond, cyc, ang0, ang1, y, h):
        """One step of size h (rad) from the grid point of ang0 to that of ang1, its reverse
        mode as `adjoint` says."""
        if self.adjoint == "packed":
            return packed_vjp(self._step, spec, flags, cond, cyc, ang0, ang1, y, h)
        if self.adjoint == "recompute":
            return jax.checkpoint(
                self._step, static_argnums=(1,), policy=jax.checkpoint_policies.nothing_saveable
            )(spec, flags, cond, cyc, ang0, ang1, y, h)
        return self._step(spec, flags, cond, cyc, ang0, ang1, y, h)

    def _step(self, spec, flags, cond, cyc, ang0, ang1, y, h):
        ref = spec.crank.load_mass
        inertia = crank_inertia(spec, cond, cyc, ang0, y)
        inv_omega = 1.0 / y.crank.omega[ref]
        a = 0.5 * h * inv_omega
        stiff_d, stiff_o = chain_diagonals(spec.crank.stiffness)
        damp_d, damp_o = chain_diagonals(spec.crank.damping)
        diag = inertia + a * damp_d + a * a * stiff_d
        off = a * damp_o + a * a * stiff_o

        # Where Heun's method would be near its stability limit on the pressure-equalisation
        # mode (h |J| > 1.6), the valve flows are scaled down (`flow_damping`), by the same
        # factor in both stages; all flow terms alike, so mass and energy stay conserved.
        f1, flow_scale = damped_vector_field(spec, flags, cond, cyc, ang0, y, h=h)

        def solve_w(k):
            # (M + aC + a^2 K) k_w = M r_w - a K r_x ;  k_x = r_x + a P k_w
            r_x, r_w = k.crank.twist, k.crank.omega
            rhs = inertia * r_w - a * chain_apply(spec.crank.stiffness, r_x)
            k_w = solve_tridiagonal(diag, off, rhs)
            k_x = r_x + a * (k_w - k_w[ref])
            return eqx.tree_at(lambda t: (t.crank.twist, t.crank.omega), k, (k_x, k_w))

        def apply_j(k):
            # J k on the crank block: (1/omega) [P k_w ; -M^-1 (K k_x + C k_w)]; zero elsewhere.
            jx = (k.crank.omega - k.crank.omega[ref]) * inv_omega
            jw = (
                -(
                    chain_apply(spec.crank.stiffness, k.crank.twist)
                    + chain_apply(spec.crank.damping, k.crank.omega)
                )
                / inertia
                * inv_omega
            )
            return jx, jw

        k1 = solve_w(jax.tree_util.tree_map(lambda d: h * d, f1))
        y_mid = jax.tree_util.tree_map(jnp.add, y, k1)
        f2, _ = damped_vector_field(spec, flags, cond, cyc, ang1, y_mid, flow_scale=flow_scale)
        r2 = jax.tree_util.tree_map(lambda d: h * d, f2)
        jx, jw = apply_j(k1)
        r2 = eqx.tree_at(
            lambda t: (t.crank.twist, t.crank.omega),
            r2,
            (r2.crank.twist - h * jx, r2.crank.omega - h * jw),
        )
        k2 = solve_w(r2)
        return jax.tree_util.tree_map(lambda y0, a1, a2: y0 + 0.5 * (a1 + a2), y, k1, k2)


class DiffraxReference(AbstractEngineSolver):
    """Adaptive diffrax reference: the same vector field with every angle-dependent quantity
    evaluated exactly at each stage (no tables). Slow; for checking the fast path.

    !!! example
        ```python
        import diffrax as dfx, jax, jaxengine as je
        ref = je.DiffraxReference(dfx.Kvaerno5(), rtol=1e-7, atol=1e-9)
        ```
    """

    solver: dfx.AbstractSolver = dfx.Kvaerno5()
    rtol: float = 1e-7
    atol: float = 1e-9
    max_steps: int = eqx.field(static=True, default=200_000)
