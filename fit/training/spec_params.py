"""`identify`: calibrate any chosen subset of spec parameters against a user loss."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from fit.training.gradient_mode import choose_mode


@dataclasses.dataclass(frozen=True)
class IdentifyReport:
    """`values`: the fitted parameters (a tuple like `select(spec)`); `initial_loss`,
    `final_loss`; `iterations`; `converged`; `message`; `at_bounds` (indices of scalars that
    moved more than the bound factor allows, flattened order); `gradient`: the mode used
    ("forward" or "reverse")."""

    values: tuple
    initial_loss: float
    final_loss: float
    iterations: int
    converged: bool
    message: str
    at_bounds: tuple
    gradient: str = "forward"


def identify(
    spec,
    loss,
    select,
    *,
    positive=True,
    bound=100.0,
    max_steps=100,
    rtol=1e-6,
    atol=1e-8,
    gradient="auto",
):
    """Fit the spec parameters picked by `select` so that `loss(spec)` is smallest.

    **Arguments:**
    - `spec`: the starting `EngineSpec`.
    - `loss`: `spec -> residual array` (least squares, Levenberg-Marquardt) or a scalar
      (minimised by BFGS); differentiated by JAX, e.g. through `je.simulate`.
    - `select`: `lambda s: (s.heat_transfer.scale, s.valves.intake_discharge, ...)`, the
      leaves to fit (each an array).
    - `positive`: fit the log of each parameter (all must be > 0), bounded to
      [p0 / bound, p0 * bound] by a tanh map; else fit them directly, unbounded.
    - `gradient`: how the derivatives are formed: "forward" (one tangent per fitted scalar),
      "reverse" (one backward sweep per residual, one in all for a scalar loss) or "auto":
      forward for least squares when there are no more scalars than residuals, for a scalar
      loss when there are at most `fit.training.gradient_mode.FORWARD_MAX_PARAMS` of them
      (a sweep back through `je.simulate` costs about 11 forward passes). Same fit either way.

    **Returns:** `(spec_fitted, IdentifyReport)`.

    !!! example
        ```python
        import equinox as eqx, jax, jaxengine as je, fit
        spec = je.presets.get("si-1cyl")
        op = je.OperatingPoint(speed_rpm=2000.0)
        meas = je.simulate(spec, op, n_cycles=1, key=jax.random.key(0)).pressure
        start = eqx.tree_at(lambda s: s.heat_transfer.scale, spec, 1.3)
        loss = lambda s: (je.simulate(s, op, n_cycles=1, key=jax.random.key(0)).pressure
                          - meas).ravel() / 1e5
        fitted, rep = fit.identify(start, loss, select=lambda s: (s.heat_transfer.scale,))
        ```
    """
    leaves0 = tuple(jnp.asarray(x, float) for x in select(spec))
    if not leaves0:
        raise ValueError("identify: select(spec) picked no parameters")
    if positive:
        bad = [i for i, x in enumerate(leaves0) if not bool(jnp.all(x > 0))]
        if bad:
            raise ValueError(
                f"identify: parameters {bad} of select(spec) are not positive; "
                "pass positive=False to fit them unbounded"
            )
    b = float(np.log(bound))

    def to_spec(z):
        if positive:
            vals = tuple(x0 * jnp.exp(b * jnp.tanh(zi / b)) for x0, zi in zip(leaves0, z))
        else:
            vals = tuple(x0 + zi for x0, zi in zip(leaves0, z))
        return eqx.tree_at(lambda s: tuple(select(s)), spec, vals), vals

    z0 = tuple(jnp.zeros_like(x) for x in leaves0)
    out0 = jnp.asarray(loss(spec))
    scalar = out0.ndim == 0

    def fn(z, _):
        return loss(to_spec(z)[0])

    n_params = sum(int(x.size) for x in leaves0)
    if scalar:
        mode = choose_mode(gradient, n_params)
        sol = optx.minimise(
            fn,
            optx.BFGS(rtol=rtol, atol=atol),
            z0,
            max_steps=max_steps,
            throw=False,
            options={"autodiff_mode": "fwd" if mode == "forward" else "bwd"},
        )
    else:
        mode = choose_mode(gradient, n_params, threshold=int(out0.size))
        sol = optx.least_squares(
            fn,
            optx.LevenbergMarquardt(rtol=rtol, atol=atol),
            z0,
            max_steps=max_steps,
            throw=False,
            options={"jac": "fwd" if mode == "forward" else "bwd"},
        )
    z = sol.value
    fitted, vals = to_spec(z)
    value = lambda out: float(out if scalar else jnp.sum(jnp.asarray(out) ** 2))
    flat_z = np.concatenate([np.ravel(np.asarray(x)) for x in z])
    at_b = (
        tuple(int(i) for i in np.nonzero(np.abs(np.tanh(flat_z / b)) > 0.99)[0]) if positive else ()
    )
    ok = bool(sol.result == optx.RESULTS.successful)
    final = value(loss(fitted))
    rep = IdentifyReport(
        values=tuple(np.asarray(v) for v in vals),
        initial_loss=value(out0),
        final_loss=final,
        iterations=int(sol.stats["num_steps"]),
        converged=ok and np.isfinite(final),
        message="successful" if ok else str(sol.result),
        at_bounds=at_b,
        gradient=mode,
    )
    return fitted, rep


del jax
