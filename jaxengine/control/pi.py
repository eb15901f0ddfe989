"""Spark controllers on MFB50: the open-loop map, and a per-cylinder PI on the map.

The PI's integrator learns each cylinder's spark correction: the spark is the map's value plus
`kp` e + the integral of `ki` e, with e = MFB50 (filtered) - target (a late burn asks for more
advance). Cycles the sensor marks invalid (misfire, out of its region) change neither the
filter nor the integrator, and the integrator stops while the spark sits at a limit and the
error pushes further (anti-windup by clamping).
"""

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxengine.control.observation import Observation
from jaxengine.control.spark_map import SparkMap


class PIState(NamedTuple):
    """The PI's memory: `integral` [n_cyl] (deg of spark), `filtered` [n_cyl] MFB50 (deg),
    the moving average's ring of the last estimates `history`/`counted` [N, n_cyl], `index`."""

    integral: Float[Array, " cyl"]
    filtered: Float[Array, " cyl"]
    history: Float[Array, "n cyl"]
    counted: Array
    index: Array


class OpenLoopMap(eqx.Module):
    """The open-loop reference: the spark map's value, whatever the sensor says.
    `target_mfb50_deg` is the MFB50 the map was calibrated for (used for scoring only).

    !!! example
        ```python
        import jax.numpy as jnp, jaxengine as je
        smap = je.control.SparkMap(jnp.array([2000.0]), jnp.array([0.4, 1.0]),
                                   jnp.array([[30.0, 22.0]]))
        ctrl = je.control.OpenLoopMap(smap)
        ```
    """

    feedforward: SparkMap
    target_mfb50_deg: float = eqx.field(static=True, default=8.0)
    spark_min_deg: float = eqx.field(static=True, default=-10.0)
    spark_max_deg: float = eqx.field(static=True, default=50.0)

    def init(self, op, n_cyl: int):
        spark = jnp.broadcast_to(self.feedforward(op.speed_rpm, op.intake_pressure_bar), (n_cyl,))
        return jnp.clip(spark, self.spark_min_deg, self.spark_max_deg), ()

    def step(self, obs: Observation, state):
        n_cyl = obs.mfb50_deg.shape[-1]
        spark = self.feedforward(obs.speed_rpm, obs.intake_pressure_bar)
        return jnp.clip(
            jnp.broadcast_to(spark, (n_cyl,)), self.spark_min_deg, self.spark_max_deg
        ), state


class MFB50PI(eqx.Module):
    """Per-cylinder PI on MFB50 with a feed-forward spark map, anti-windup and spark limits.

    **Fields:** `feedforward` (`SparkMap`); `kp`, `ki` (deg of spark per deg of MFB50 error,
    per cycle for `ki`); `target_mfb50_deg` (deg after firing TDC); `filter_constant` (weight
    of a new estimate in a first-order filter, 1 = none: the continuous relaxation of the
    averaging length, about 2 / (N + 1) for an N-cycle average); `average_cycles` (static: a
    trailing N-cycle mean of the valid estimates before the filter, the paper's 14, or 1);
    `spark_min_deg`, `spark_max_deg` (limits, deg before TDC).

    !!! example
        ```python
        import jax.numpy as jnp, jaxengine as je
        smap = je.control.SparkMap(jnp.array([2000.0]), jnp.array([0.4, 1.0]),
                                   jnp.array([[30.0, 22.0]]))
        pi = je.control.MFB50PI(smap, kp=0.1, ki=0.2, target_mfb50_deg=8.0)
        spark, state = pi.init(je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.7), 4)
        ```
    """

    feedforward: SparkMap
    kp: Float[Array, ""]
    ki: Float[Array, ""]
    target_mfb50_deg: Float[Array, "..."]
    filter_constant: Float[Array, ""]
    average_cycles: int = eqx.field(static=True)
    spark_min_deg: float = eqx.field(static=True)
    spark_max_deg: float = eqx.field(static=True)

    def __init__(
        self,
        feedforward: SparkMap,
        *,
        kp=0.1,
        ki=0.2,
        target_mfb50_deg=8.0,
        filter_constant=1.0,
        average_cycles: int = 1,
        spark_min_deg: float = -10.0,
        spark_max_deg: float = 50.0,
    ):
        if int(average_cycles) < 1:
            raise ValueError(f"MFB50PI: average_cycles must be >= 1, got {average_cycles}")
        if not spark_min_deg < spark_max_deg:
            raise ValueError(
                f"MFB50PI: spark_min_deg={spark_min_deg} must be below spark_max_deg="
                f"{spark_max_deg}"
            )
        self.feedforward = feedforward
        self.kp = jnp.asarray(kp, float)
        self.ki = jnp.asarray(ki, float)
        self.target_mfb50_deg = jnp.asarray(target_mfb50_deg, float)
        self.filter_constant = jnp.asarray(filter_constant, float)
        self.average_cycles = int(average_cycles)
        self.spark_min_deg = float(spark_min_deg)
        self.spark_max_deg = float(spark_max_deg)

    def init(self, op, n_cyl: int):
        """Spark [n_cyl] of the first cycle (the map's) and the zero state."""
        spark = self.feedforward(op.speed_rpm, op.intake_pressure_bar)
        spark = jnp.clip(jnp.broadcast_to(spark, (n_cyl,)), self.spark_min_deg, self.spark_max_deg)
        target = jnp.broadcast_to(self.target_mfb50_deg, (n_cyl,))
        n = self.average_cycles
        state = PIState(
            jnp.zeros((n_cyl,)),
            target,
            jnp.zeros((n, n_cyl)),
            jnp.zeros((n, n_cyl), bool),
            jnp.zeros((), jnp.int32),
        )
        return spark, state

    def step(self, obs: Observation, state: PIState):
        """Spark [n_cyl] for the next cycle from this cycle's observation."""
        valid = obs.valid
        x = jnp.where(valid, obs.mfb50_deg, 0.0)
        history = state.history.at[state.index].set(x)
        counted = state.counted.at[state.index].set(valid)
        n_valid = jnp.sum(counted, axis=0)
        mean = jnp.sum(jnp.where(counted, history, 0.0), axis=0) / jnp.maximum(n_valid, 1)
        filtered = jnp.where(
            valid, state.filtered + self.filter_constant * (mean - state.filtered), state.filtered
        )
        error = filtered - self.target_mfb50_deg
        ff = self.feedforward(obs.speed_rpm, obs.intake_pressure_bar)
        candidate = state.integral + self.ki * error
        free = ff + self.kp * error + candidate
        winding = ((free > self.spark_max_deg) & (error > 0)) | (
            (free < self.spark_min_deg) & (error < 0)
        )
        integral = jnp.where(valid & ~winding, candidate, state.integral)
        spark = jnp.clip(ff + self.kp * error + integral, self.spark_min_deg, self.spark_max_deg)
        index = (state.index + 1) % self.average_cycles
        return spark, PIState(integral, filtered, history, counted, index)
