"""Spark-loop gains tuned by gradient descent through engine, sensor and controller together.

The cost of a batch of transients (`loop_cost`) is differentiated with `jax.grad` through
`je.simulate_closed_loop`; optax's Adam moves the gains, kept in range by their
parametrisation: kp = softplus, ki and the filter constant in (0, 1) by a sigmoid (the
averaging length relaxed to a first-order filter). The objective weighs:

- tracking: the squared error of the true MFB50 to its target, every cycle;
- effort: the squared cycle-to-cycle spark change (a calm spark, no dither passed through);
- knock: the squared distance below `knock_limit_deg` of MFB50 (early phasing knocks).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxengine as je
from fit.control.transients import Transient, stack


def loop_cost(
    result, *, effort_weight: float = 0.2, knock_limit_deg: float = 2.0, knock_weight: float = 1.0
):
    """The scalar tuning objective (deg^2) of a (batched) `ClosedLoopResult`; misfires skipped.

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je, fit
        spec = je.presets.get("si-1cyl")
        smap = je.control.SparkMap(jnp.array([2000.0]), jnp.array([0.6]), jnp.array([[20.0]]))
        loop = je.simulate_closed_loop(spec, je.OperatingPoint(intake_pressure_bar=0.6),
                                       je.control.MFB50PI(smap), n_cycles=4,
                                       key=jax.random.key(0))
        float(fit.control.loop_cost(loop)) > 0
        ```
    """
    mfb50 = result.mfb50_true
    ok = jnp.isfinite(mfb50)
    x = jnp.where(ok, mfb50, result.mfb50_target)
    tracking = jnp.sum(jnp.where(ok, (x - result.mfb50_target) ** 2, 0.0)) / jnp.maximum(
        jnp.sum(ok), 1
    )
    effort = jnp.mean(jnp.diff(result.spark_advance_deg, axis=-2) ** 2)
    knock = jnp.mean(jax.nn.relu(knock_limit_deg - x) ** 2)
    return tracking + effort_weight * effort + knock_weight * knock


def run_transients(
    spec, controller, schedules, burn_rate_factors, keys, *, observe=None, step_deg=1.0, solver=None
):
    """`je.simulate_closed_loop` over stacked transients (`stack`), vmapped: a batched
    `ClosedLoopResult` [n_transients, ...]; each warms up at its schedule's first point.

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je, fit
        spec = je.presets.get("si-1cyl")
        smap = je.control.SparkMap(jnp.array([2000.0]), jnp.array([0.6]), jnp.array([[20.0]]))
        ts = [fit.control.transient("faster fuel", n_cycles=4, onset=1, ramp=1,
                                    burn_rate_factor=(1.0, 1.2))]
        sched, burn = fit.control.stack(ts)
        runs = fit.control.run_transients(spec, je.control.MFB50PI(smap), sched, burn,
                                          jax.random.split(jax.random.key(0), 1))
        ```
    """
    n_cycles = int(burn_rate_factors.shape[1])

    def one(s, b, k):
        first = jax.tree_util.tree_map(lambda x: x[0], s)
        return je.simulate_closed_loop(
            spec,
            first,
            controller,
            n_cycles=n_cycles,
            key=k,
            schedule=s,
            burn_rate_factor=b,
            observe=observe,
            step_deg=step_deg,
            solver=solver,
        )

    return jax.vmap(one)(schedules, burn_rate_factors, keys)


def _gains(theta):
    return jax.nn.softplus(theta[0]), jax.nn.sigmoid(theta[1]), jax.nn.sigmoid(theta[2])


def _theta(pi: je.control.MFB50PI):
    inv_softplus = lambda y: jnp.log(jnp.expm1(jnp.maximum(y, 1e-4)))
    logit = lambda y: jnp.log(y / (1 - y))
    clip = lambda y: jnp.clip(y, 1e-3, 1 - 1e-3)
    return jnp.stack([inv_softplus(pi.kp), logit(clip(pi.ki)), logit(clip(pi.filter_constant))])


def tune_pi(
    spec,
    pi: je.control.MFB50PI,
    transients: list[Transient],
    *,
    key,
    steps: int = 12,
    learning_rate: float = 0.15,
    observe=None,
    step_deg: float = 1.0,
    cost_options: dict | None = None,
    progress=None,
    solver=None,
):
    """Gains (kp, ki, filter constant) of `pi` that lower `loop_cost` on `transients`.

    **Returns:** `(tuned_pi, history)`, history a list of dicts (step, cost, kp, ki,
    filter_constant), the best step's gains returned. `progress(step, cost)` is called per step.
    `solver` defaults to `je.LinearlyImplicitTrapezoid(adjoint="packed")`: this is reverse mode
    only, where the packed adjoint is the cheapest (benchmarks/gradient_cost.py).

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je, fit
        spec = je.presets.get("si-1cyl")
        smap = je.control.SparkMap(jnp.array([2000.0]), jnp.array([0.6]), jnp.array([[20.0]]))
        ts = [fit.control.transient("faster fuel", n_cycles=6, onset=1, ramp=2,
                                    burn_rate_factor=(1.0, 1.2))]
        pi, hist = fit.control.tune_pi(spec, je.control.MFB50PI(smap), ts,
                                       key=jax.random.key(0), steps=1)
        ```
    """
    sched, burn = stack(transients)
    keys = jax.random.split(key, len(transients))
    opts = cost_options or {}
    solver = je.LinearlyImplicitTrapezoid(adjoint="packed") if solver is None else solver

    @eqx.filter_jit
    def cost_and_grad(theta, pi):
        def cost(theta):
            kp, ki, alpha = _gains(theta)
            ctrl = eqx.tree_at(lambda c: (c.kp, c.ki, c.filter_constant), pi, (kp, ki, alpha))

            runs = run_transients(
                spec, ctrl, sched, burn, keys, observe=observe, step_deg=step_deg, solver=solver
            )
            return loop_cost(runs, **opts)

        return jax.value_and_grad(cost)(theta)

    theta = _theta(pi)
    optimiser = optax.adam(learning_rate)
    state = optimiser.init(theta)
    history, best = [], (np.inf, theta)
    for i in range(int(steps)):
        value, grad = cost_and_grad(theta, pi)
        kp, ki, alpha = (float(g) for g in _gains(theta))
        history.append(
            {"step": i, "cost": float(value), "kp": kp, "ki": ki, "filter_constant": alpha}
        )
        if progress is not None:
            progress(i, float(value))
        if float(value) < best[0]:
            best = (float(value), theta)
        updates, state = optimiser.update(grad, state)
        theta = optax.apply_updates(theta, updates)
    kp, ki, alpha = _gains(best[1])
    return eqx.tree_at(lambda c: (c.kp, c.ki, c.filter_constant), pi, (kp, ki, alpha)), history
