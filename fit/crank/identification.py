"""Crank-train identification (paper 002, eq. 13): J, K, C from measured crank speed, with the
measured cylinder pressures as inputs, by Levenberg-Marquardt (optimistix) or optax.

The fitted parameters are the logs of the N_L inertias, N_L-1 stiffnesses and N_L-1 dampings
(16 for dmb-i4), bounded by a tanh map to [p0 / bound, p0 * bound] around the starting spec.
Per operating point the initial twists and speeds of the masses and one load torque per cycle
are fitted alongside (nuisance parameters), so no warm-up transient and no dyno model enter
the residual. The residual is the speed error at the sensor masses, divided by `noise_rad_s`.
"""

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

import jaxengine as je
from fit.crank.cases import crank_cases
from fit.crank.problem import CrankProblem, ScaledProblem, linearisation
from fit.crank.report import CrankReport, describe_combination, identifiability, parameter_names
from fit.training.gradient_mode import choose_mode


def identify_crank(
    spec,
    data,
    *,
    method="lm",
    signals=("sensor", "encoder"),
    noise_rad_s=1.0,
    substeps=1,
    ops=None,
    bound=20.0,
    max_steps=100,
    rtol=None,
    atol=None,
    threshold=1e-3,
    optimizer=None,
    steps=3000,
    progress=False,
    rotor_inertia=None,
    average_cycles=None,
    fit_friction=True,
    gradient="auto",
):
    """Identify `spec.crank` (inertias, stiffnesses, dampings) from measured speed and pressure.

    **Arguments:**
    - `spec`: the engine spec; its crank values are the starting point and the bounds' centre.
    - `data`: a `je.io.Dataset`, a `je.SimResult` or a vmapped batch of them (several operating
      points are fitted jointly), holding `pressure`, `crank_angle_deg` and the speeds named by
      `signals` ("sensor": `omega` at `spec.crank.sensor_mass`, "encoder": `encoder_omega` at
      `spec.crank.encoder_mass`); `load_torque` is used as the starting load when present.
    - `method`: "lm" (optimistix Levenberg-Marquardt, the paper's method) or "optax" (default
      `optax.lbfgs()` through `fit.train`; `optimizer=` and `steps=`).
    - `noise_rad_s`: the speed noise of each signal (weights the residual).
    - `substeps`: integration steps per recorded sample (pressure interpolated between samples);
      use the simulator's `output_step_deg / step_deg` for simulated data.
    - `bound`: each parameter stays within [p0 / bound, p0 * bound].
    - `average_cycles`: ensemble-average each operating point's record into its mean run of this
      many consecutive cycles before fitting (noise weight scaled by 1/sqrt(windows)): long
      noisy records at the cost of a short one. None fits the record as it is.
    - `fit_friction`: fit a per-cycle correction of the friction torque on the throws (estimated
      from the spec's FMEP law at the peak pressures) as one more nuisance per cycle: a friction
      step at a cycle boundary rings the free end, and the first cycles' peaks are not in the
      record.
    - `gradient` (`method="optax"`): "forward" (the residual's block forward-mode Jacobian,
      3 N_L - 2 + 2 N_L + 2 n_cycles tangents per operating point, contracted with the residual),
      "reverse" (one backward sweep) or "auto" (`fit.training.gradient_mode.choose_mode` on
      the tangents per point: reverse for dmb-i4, whose 32 tangents cost about 4x the reverse
      sweep, benchmarks/fit_speed.py). Levenberg-Marquardt always uses the forward Jacobian.

    **Returns:** `(spec_fitted, CrankReport)`.

    !!! example
        ```python
        import jax, jaxengine as je, fit
        spec = je.presets.get("dmb-i4")
        op = je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.8)
        res = je.simulate(spec, op, n_cycles=3, key=jax.random.key(0), output_step_deg=0.5)
        fitted, report = fit.identify_crank(spec, res)
        print(report.summary())
        ```
    """
    if method not in ("lm", "optax"):
        raise ValueError(f"method must be 'lm' or 'optax', got {method!r}")
    choose_mode(gradient, 0)  # validate early
    if not bound > 1:
        raise ValueError(f"bound must be > 1 (a factor around the starting values), got {bound}")
    cases, init = crank_cases(
        spec,
        data,
        signals=signals,
        noise_rad_s=noise_rad_s,
        substeps=substeps,
        ops=ops,
        rotor_inertia=rotor_inertia,
        average_cycles=average_cycles,
    )
    n_l = spec.crank.n_masses
    c = spec.crank
    log0 = jnp.log(jnp.concatenate([c.inertia, c.stiffness, c.damping]))
    problem = CrankProblem(spec, log0, float(math.log(bound)), init["masses"])
    n_ops = init["load"].shape[0]
    y0 = {
        "z": jnp.zeros(3 * n_l - 2),
        "twist": jnp.zeros((n_ops, n_l)),
        "domega": jnp.zeros((n_ops, n_l)),
        "load": jnp.asarray(init["load"], float),
    }
    if fit_friction:
        y0["friction"] = jnp.zeros_like(y0["load"])
    args = (cases, jnp.asarray(init["omega"], float))
    eps = float(jnp.finfo(jnp.result_type(float)).eps)
    rtol = (1e-7 if eps < 1e-10 else 1e-5) if rtol is None else rtol
    atol = (1e-7 if eps < 1e-10 else 1e-5) if atol is None else atol
    resid = eqx.filter_jit(problem.residual)
    rms = lambda r: float(jnp.sqrt(jnp.mean(r**2)))
    # Scaling: every unknown in units of its own Jacobian column at the start, so LM's damping
    # (and Adam's step) treat a log-stiffness and a load torque alike.
    r0, jac0 = linearisation(problem, y0, args)
    initial = rms(r0)
    flat0, unravel = ravel_pytree(y0)
    norms = jnp.linalg.norm(jac0, axis=0)
    flat_scale = jnp.where(norms > 0, 1.0 / jnp.maximum(norms, 1e-300), 1.0)
    scale = unravel(flat_scale)
    train_report = None
    if method == "lm":
        scaled = ScaledProblem(problem, y0, scale)
        solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
        u0 = jax.tree_util.tree_map(jnp.zeros_like, y0)
        sol = _lm(scaled, solver, u0, args, max_steps)
        y = scaled.unscale(sol.value)
        final = rms(resid(y, args))
        iterations = int(sol.stats["num_steps"])
        ok = bool(sol.result == optx.RESULTS.successful)
        message = (
            "successful"
            if ok
            else ("max_steps reached" if iterations >= max_steps else str(sol.result))
        )
    else:
        from fit.training.loop import train

        # L-BFGS (zoom line search): on this ill-conditioned problem it ends with an 8x lower
        # residual than Adam in the same 800 steps (benchmarks/fit_crank.py)
        opt = _default_lbfgs() if optimizer is None else optimizer
        # forward: the block Jacobian, one tangent per train parameter and own nuisance of a
        # point (32 for dmb-i4 with 2 cycles) at about 1.1 forward passes each, against about 9
        # for the reverse sweep (benchmarks/fit_speed.py): "auto" goes by that count
        n_tangents = int(y0["z"].size) + sum(int(y0[k][0].size) for k in y0 if k != "z")
        mode = choose_mode(gradient, n_tangents)
        scaled = ScaledProblem(problem, y0, scale)
        plain = ScaledProblem(problem, y0, scale, plain=mode == "reverse")
        u, train_report = train(
            jax.tree_util.tree_map(jnp.zeros_like, y0),
            _SumOfSquares(plain, args),
            {"dummy": jnp.zeros((1,))},
            optimizer=opt,
            steps=steps,
            progress=progress,
            description="crank fit (optax)",
            gradient="reverse",  # the problem's own forward-mode derivative when not plain
        )
        iterations = train_report.steps
        losses = train_report.train_loss
        tail = losses[-max(len(losses) // 10, 2) :]
        ok = bool(np.isfinite(losses[-1]) and (np.max(tail) - np.min(tail)) < 1e-3 * np.min(tail))
        message = "loss settled" if ok else "loss still falling (raise steps)"
        y = scaled.unscale(u)
        final = rms(resid(y, args))
    crank_fit = problem.crank(y["z"])
    fitted = eqx.tree_at(lambda s: s.crank, spec, crank_fit)
    sv, vt = identifiability(problem, y, args)
    names = parameter_names(n_l)
    unident = tuple(
        describe_combination(vt[k], names) for k in range(len(sv)) if sv[k] < threshold * sv[0]
    )
    zb = np.abs(np.tanh(np.asarray(y["z"]) / problem.bound))
    at_bounds = tuple(n for n, v in zip(names, zb) if v > 0.99)
    freq, _, zeta = je.modal_analysis(fitted)
    values = np.exp(np.asarray(problem.log0 + problem.bound * jnp.tanh(y["z"] / problem.bound)))
    ok = ok and np.isfinite(final)
    report = CrankReport(
        names=names,
        values=values,
        singular_values=sv,
        singular_vectors=vt,
        threshold=threshold,
        unidentifiable=unident,
        natural_frequencies_hz=np.asarray(freq),
        modal_damping=np.asarray(zeta),
        iterations=iterations,
        initial_residual=initial,
        final_residual=final,
        converged=ok,
        message=message,
        at_bounds=at_bounds,
        total_inertia=float(jnp.sum(crank_fit.inertia)),
        load_torque=np.asarray(y["load"]),
        method="levenberg-marquardt" if method == "lm" else "optax",
        train_report=train_report,
        crb_std=1.0 / np.maximum(sv, 1e-300),
    )
    return fitted, report


class _SumOfSquares(eqx.Module):
    """The optax path's loss, a module (its arrays traced, not captured), so that `train`'s
    compiled step serves every fit with the same shapes."""

    problem: ScaledProblem
    args: tuple

    def __call__(self, u, batch):
        del batch
        return jnp.sum(self.problem(u, self.args) ** 2)


@functools.cache
def _default_lbfgs():
    import optax

    return optax.lbfgs()


@eqx.filter_jit
def _lm(fn, solver, u0, args, max_steps):
    return optx.least_squares(fn, solver, u0, args, max_steps=max_steps, throw=False)
