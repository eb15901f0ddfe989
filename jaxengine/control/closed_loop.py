"""`simulate_closed_loop`: the engine, a sensor and a spark controller, cycle by cycle in one scan.

The controller (`init(op, n_cyl) -> (spark, state)`, `step(observation, state) -> (spark,
state)`) is any `eqx.Module`; the observation function turns a cycle's signals into what the
controller sees (`ideal_sensor`, `pressure_sensor`, or a virtual sensor passed in by the caller,
so that `jaxengine` does not import `estimators`). Under `jax.jit`, `jax.vmap` and `jax.grad`.
"""

from typing import cast

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxengine.control.loop_hook import ClosedLoop
from jaxengine.control.observation import Observation, ideal_sensor, wiebe_mfb50
from jaxengine.simulator import OperatingPoint, SimResult, simulate


LOOP_MESSAGES = {
    4: "a cylinder's spark sat at a limit for 10 or more consecutive cycles",
    5: "a cylinder misfired 3 or more cycles in a row",
}
"""Loop result codes beyond the simulator's (1-3, `SimResult.result`)."""


class ClosedLoopResult(eqx.Module):
    """A closed-loop run, per recorded cycle and cylinder [n_cycles, n_cyl] unless noted.

    **Fields:** `sim` (the `SimResult`, every label included); `spark_advance_deg` (the spark
    each event ran with, deg before TDC); `mfb50_true` (deg after TDC, from the event's
    combustion law; NaN for a misfire); `mfb50_est` (the sensor's estimate of that event) and
    `estimate_valid`; `mfb50_target`; `imep_pa` (Pa); `indicated_efficiency` (gross work over
    the fuel's lower heating value); `saturated` (spark at a limit); `result` (0 fine, 1-3 the
    simulator's codes, 4-5 `LOOP_MESSAGES`).
    """

    sim: SimResult
    spark_advance_deg: Float[Array, "cycles cyl"]
    mfb50_true: Float[Array, "cycles cyl"]
    mfb50_est: Float[Array, "cycles cyl"]
    estimate_valid: Bool[Array, "cycles cyl"]
    mfb50_target: Float[Array, "cycles cyl"]
    imep_pa: Float[Array, "cycles cyl"]
    indicated_efficiency: Float[Array, "cycles cyl"]
    saturated: Bool[Array, "cycles cyl"]
    result: Int[Array, ""]


def _longest_run(flags):
    """Longest run of True along axis 0 of [C, n] (per column), as [n]."""

    def body(run, f):
        run = jnp.where(f, run + 1, 0)
        return run, run

    _, runs = jax.lax.scan(body, jnp.zeros(flags.shape[1:], jnp.int32), flags)
    return jnp.max(runs, axis=0)


def _check_controller(controller, op, n_cyl):
    """The controller's spark shape and dtype, from `init` and one `step`, before compiling."""
    name = type(controller).__name__
    spark0, state = jax.eval_shape(lambda: controller.init(op, n_cyl))
    if getattr(spark0, "shape", None) != (n_cyl,):
        raise ValueError(
            f"simulate_closed_loop: {name}.init gives spark of shape "
            f"{getattr(spark0, 'shape', type(spark0).__name__)}; it must be [n_cylinders] "
            f"= ({n_cyl},)"
        )
    zeros = jnp.zeros((n_cyl,))
    obs = Observation(
        zeros,
        zeros > 0,
        zeros,
        jnp.asarray(2000.0),
        jnp.asarray(0.6),
        jnp.zeros((n_cyl,), jnp.int32),
    )
    state = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), state)
    spark1, state1 = jax.eval_shape(lambda: controller.step(obs, state))
    if getattr(spark1, "shape", None) != (n_cyl,) or not jnp.issubdtype(spark1.dtype, jnp.floating):
        raise ValueError(
            f"simulate_closed_loop: {name}.step gives spark {getattr(spark1, 'shape', spark1)} of "
            f"dtype {getattr(spark1, 'dtype', '?')}; it must be a float array [n_cylinders] "
            f"= ({n_cyl},)"
        )
    if jax.tree_util.tree_structure(state1) != jax.tree_util.tree_structure(state):
        raise ValueError(
            f"simulate_closed_loop: {name}.step returns a state of another structure than init's"
        )


def simulate_closed_loop(
    spec,
    op: OperatingPoint,
    controller,
    *,
    n_cycles: int,
    key,
    schedule: OperatingPoint | None = None,
    observe=None,
    burn_rate_factor=None,
    step_deg: float = 1.0,
    output_step_deg: float = 1.0,
    warmup_cycles: int = 3,
    solver=None,
) -> ClosedLoopResult:
    """Run `n_cycles` cycles with the spark of each chosen by `controller` from the last ones.

    **Arguments:**
    - `spec`, `op`, `n_cycles`, `key`, `schedule`, `step_deg`, `output_step_deg`,
      `warmup_cycles`, `solver`: as for `je.simulate` (a schedule from `je.maps.ramp` / `hold` /
      `schedule`; its spark is the controller's to set).
    - `controller`: e.g. `je.control.MFB50PI`, `je.control.OpenLoopMap`.
    - `observe`: `CycleSignals -> Observation` (default `je.control.ideal_sensor(spec)`).
    - `burn_rate_factor`: [n_cycles] disturbance dividing flame development and burn duration
      (a fuel with more ethanol burns faster: > 1); None for none.

    **Returns:** a `ClosedLoopResult`.

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je
        spec = je.presets.get("dmb-i4")
        smap = je.control.SparkMap(jnp.array([2000.0]), jnp.array([0.4, 1.0]),
                                   jnp.array([[30.0, 22.0]]))
        pi = je.control.MFB50PI(smap, kp=0.1, ki=0.3, target_mfb50_deg=8.0)
        op = je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.6)
        loop = je.simulate_closed_loop(spec, op, pi, n_cycles=6, key=jax.random.key(0))
        loop.mfb50_true.shape, loop.spark_advance_deg.shape   # (6, 4) (6, 4)
        ```
    """
    if spec.combustion.kind != "si":
        raise ValueError(
            "simulate_closed_loop: the spark loop needs a spark-ignition spec "
            f"(combustion.kind = 'si'), got {spec.combustion.kind!r}"
        )
    n_cyl = spec.n_cylinders
    for name in ("init", "step"):
        if not callable(getattr(controller, name, None)):
            raise TypeError(
                f"simulate_closed_loop: controller {type(controller).__name__} has no {name}(); "
                "it needs init(op, n_cyl) -> (spark, state) and step(obs, state) -> (spark, state)"
            )
    observe = ideal_sensor(spec) if observe is None else observe
    if callable(getattr(observe, "check", None)):
        observe.check(spec, output_step_deg)  # e.g. a sensor trained for another engine
    _check_controller(controller, op, n_cyl)
    if burn_rate_factor is not None:
        burn_rate_factor = jnp.asarray(burn_rate_factor, float)
        if burn_rate_factor.shape not in ((), (n_cycles,)):
            raise ValueError(
                f"simulate_closed_loop: burn_rate_factor has shape {burn_rate_factor.shape}; "
                f"give a number or one value per cycle, ({n_cycles},)"
            )
        burn_rate_factor = jnp.broadcast_to(burn_rate_factor, (n_cycles,))
    hook = ClosedLoop(
        controller,
        observe,
        burn_rate_factor,
        spec.crank.sensor_mass,
        float(output_step_deg),
    )
    sim, outs = cast(
        tuple,
        simulate(
            spec,
            op,
            n_cycles=n_cycles,
            key=key,
            schedule=schedule,
            step_deg=step_deg,
            output_step_deg=output_step_deg,
            warmup_cycles=warmup_cycles,
            solver=solver,
            hook=hook,
        ),
    )
    spark, est, valid, _, lag = outs  # [n_cycles + 1, n_cyl]: the observation at cycle k
    # The event of cycle j is observed at cycle j + lag.
    rows = jnp.arange(n_cycles)[:, None] + lag[0][None, :]
    cols = jnp.arange(n_cyl)[None, :]
    est_ev, valid_ev = est[rows, cols], valid[rows, cols]
    spark = spark[:n_cycles]
    mfb50 = wiebe_mfb50(sim.wiebe, float(spec.combustion.wiebe_a))
    afr = jnp.asarray((op if schedule is None else schedule).afr, float)
    afr = afr[:, None] if afr.ndim == 1 else afr  # a schedule's [n_cycles]
    fuel = sim.trapped_mass * (1 - sim.residual_fraction) / (afr + 1.0)
    efficiency = (
        sim.imep_pa * spec.geometry.displacement / (fuel * spec.combustion.lower_heating_value)
    )
    target = getattr(controller, "target_mfb50_deg", jnp.nan)
    saturated = (spark <= controller.spark_min_deg + 1e-6) | (
        spark >= controller.spark_max_deg - 1e-6
    )
    code = jnp.where(
        sim.result != 0,
        sim.result,
        jnp.where(
            jnp.any(_longest_run(saturated) >= 10),
            4,
            jnp.where(jnp.any(_longest_run(sim.misfire) >= 3), 5, 0),
        ),
    )
    return ClosedLoopResult(
        sim=sim,
        spark_advance_deg=spark,
        mfb50_true=mfb50,
        mfb50_est=jnp.where(valid_ev, est_ev, jnp.nan),
        estimate_valid=valid_ev,
        mfb50_target=jnp.broadcast_to(jnp.asarray(target, float), (n_cycles, n_cyl)),
        imep_pa=sim.imep_pa,
        indicated_efficiency=efficiency,
        saturated=saturated,
        result=code,
    )
