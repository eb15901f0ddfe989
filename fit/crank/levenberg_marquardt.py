"""Levenberg-Marquardt for the crank fit, with the Jacobian formed only where a step is accepted.

The iteration is optimistix's `LevenbergMarquardt` (0.1.0): the damped step solves
[J; sqrt(lambda) I] d = -[r; 0] by QR with lambda = 1 / step_size, the classical trust region
(accept when the actual reduction of 0.5 |r|^2 is at least 0.01 of the predicted one, step size
x3.5 when it is 0.99 of it, x0.25 on a rejection) and its Cauchy stopping test (step and
residual change both below atol + rtol |value| in the max norm). Every optimistix step
linearises the residual at the trial point, accepted or not; here a trial point costs one
forward pass and the block linearisation (`CrankProblem.block_linearisation`, 32 tangents of
dmb-i4, about 30 forward passes) runs only where the step is accepted. The start point's
linearisation (which also sets the unknowns' scaling) is the caller's; the last accepted one
comes back with the result (the identifiability report's Jacobian). Each piece is one
module-level compiled program, so a repeat fit with the same shapes compiles nothing.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from fit.crank.problem import linearisation


_LOW_CUTOFF, _HIGH_CUTOFF = 0.01, 0.99
_LOW_CONSTANT, _HIGH_CONSTANT = 0.25, 3.5


@dataclasses.dataclass(frozen=True)
class LMResult:
    """The accepted point y (unscaled pytree), its flat residual and Jacobian d r / d y
    (columns in `ravel_pytree(y)` order), the steps taken (trial points, the start included),
    the accepted ones, and whether the stopping test held (else `max_steps` ran out)."""

    y: dict
    residual: jax.Array
    jacobian: jax.Array
    steps: int
    accepted: int
    converged: bool


def _at(y0, scale, u):
    """The unknowns' pytree at the flat scaled point u: y0 + u * scale, leaf by leaf."""
    flat0, unravel = ravel_pytree(y0)
    return unravel(flat0 + u * ravel_pytree(scale)[0])


@eqx.filter_jit
def _evaluate(problem, y0, scale, u, args):
    """The flat residual at the scaled point u, one forward pass."""
    return problem.residual_plain(_at(y0, scale, u), args).reshape(-1)


@eqx.filter_jit
def _linearise(problem, y0, scale, u, args):
    """`linearisation` at the scaled point u."""
    return linearisation(problem, _at(y0, scale, u), args)


@eqx.filter_jit
def _propose(u, r, jac, scale_flat, step_size):
    """The damped step from u (scaled unknowns): least squares [J; sqrt(lam) I] x = [r; 0],
    u - x, with J the Jacobian in the scaled unknowns and lam = 1 / step_size."""
    eps = jnp.finfo(step_size.dtype).eps
    ok = step_size > eps
    lam = jnp.where(ok, 1 / jnp.where(ok, step_size, 1), jnp.finfo(step_size.dtype).max)
    j_u = jac * scale_flat[None, :]
    n = u.shape[0]
    a = jnp.concatenate([j_u, jnp.sqrt(lam) * jnp.eye(n, dtype=j_u.dtype)], 0)
    b = jnp.concatenate([r, jnp.zeros(n, r.dtype)])
    q, rr = jnp.linalg.qr(a, mode="reduced")
    x = jax.scipy.linalg.solve_triangular(rr, q.T @ b, lower=False)
    return u - x


@eqx.filter_jit
def _judge(u, u_eval, r, jac, scale_flat, r_eval, step_size):
    """The trust region's verdict on the trial point: (accept, good, new step size)."""
    d = u_eval - u
    rtr = jnp.sum(r**2)
    predicted = 0.5 * (jnp.sum((jac @ (d * scale_flat) + r) ** 2) - rtr)
    actual = 0.5 * jnp.sum(r_eval**2) - 0.5 * rtr
    accept = actual <= _LOW_CUTOFF * predicted
    good = (actual < _HIGH_CUTOFF * predicted) & (predicted < 0)
    mul = jnp.where(good, _HIGH_CONSTANT, 1.0)
    mul = jnp.where(accept, mul, _LOW_CONSTANT)
    return accept, mul * step_size


@eqx.filter_jit
def _stop(rtol, atol, u_new, u_old, r_new, r_old):
    """optimistix's Cauchy test in the max norm: the step and the residual change both small."""
    y_scale = atol + rtol * jnp.abs(u_new)
    f_scale = atol + rtol * jnp.abs(r_new)
    y_ok = jnp.max(jnp.abs(u_new - u_old) / y_scale) < 1
    f_ok = jnp.max(jnp.abs(r_new - r_old) / f_scale) < 1
    return y_ok & f_ok


def levenberg_marquardt(problem, y0, scale, args, r0, jac0, *, rtol, atol, max_steps):
    """Minimise |r(y)|^2 of a `CrankProblem` from `y0` in the scaled unknowns u
    (y = y0 + u * scale, leaf by leaf, u starting at 0), given the residual `r0` and Jacobian
    `jac0` at `y0` (`fit.crank.problem.linearisation`); at most `max_steps` trial points, the
    start counted.

    Returns an `LMResult`: the fitted y with the residual and Jacobian there.

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je
        from fit.crank import CrankProblem, crank_cases
        from fit.crank.levenberg_marquardt import levenberg_marquardt
        from fit.crank.problem import linearisation
        spec = je.presets.get("dmb-i4")
        res = je.simulate(spec, je.OperatingPoint(speed_rpm=2000.0), n_cycles=2,
                          key=jax.random.key(0), output_step_deg=2.0)
        cases, init = crank_cases(spec, res)
        c = spec.crank
        log0 = jnp.log(jnp.concatenate([c.inertia, c.stiffness, c.damping]))
        problem = CrankProblem(spec, log0, 3.0, init["masses"])
        y0 = {"z": jnp.zeros(16), "twist": jnp.zeros((1, 6)), "domega": jnp.zeros((1, 6)),
              "load": jnp.asarray(init["load"], float)}
        args = (cases, jnp.asarray(init["omega"], float))
        r0, jac0 = linearisation(problem, y0, args)
        scale = jax.tree_util.tree_map(jnp.ones_like, y0)
        out = levenberg_marquardt(problem, y0, scale, args, r0, jac0,
                                  rtol=1e-6, atol=1e-6, max_steps=3)
        # out.steps == 3; out.residual is r at out.y
        ```
    """
    flat0 = ravel_pytree(y0)[0]
    scale_flat = ravel_pytree(scale)[0]
    dtype = flat0.dtype
    rtol_a, atol_a = jnp.asarray(rtol, dtype), jnp.asarray(atol, dtype)
    u = jnp.zeros_like(flat0)
    r, jac = r0, jac0
    # step 1 (optimistix: the start is accepted, against a zero residual)
    stop = bool(_stop(rtol_a, atol_a, u, u, r, jnp.zeros_like(r)))
    step_size = jnp.asarray(1.0, dtype)
    steps, accepted = 1, 1
    while not stop and steps < max_steps:
        u_eval = _propose(u, r, jac, scale_flat, step_size)
        r_eval = _evaluate(problem, y0, scale, u_eval, args)
        accept, step_size = _judge(u, u_eval, r, jac, scale_flat, r_eval, step_size)
        steps += 1
        if bool(accept):
            accepted += 1
            r_new, jac = _linearise(problem, y0, scale, u_eval, args)
            stop = bool(_stop(rtol_a, atol_a, u_eval, u, r_new, r))
            u, r = u_eval, r_new
    y = _at(y0, scale, u)
    return LMResult(
        y=y, residual=r, jacobian=jac, steps=steps, accepted=accepted, converged=bool(stop)
    )
