"""MBT seeking: extremum seeking on the sensor's work estimate, for when the best MFB50 drifts.

A sinusoidal spark dither of `amplitude_deg` over `period_cycles` cycles rides on the map's
spark; the work of each observed event, high-passed by a slow mean and normalised by it, times
that event's own dither, estimates the slope d(work)/d(spark), and the spark offset climbs it
(Krstic & Wang, Automatica 36, 2000; Hellstrom et al., Control Eng. Practice 21, 2013, for spark
on combustion data). It needs no MFB50 target; it does need a work estimate of each cylinder.
"""

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxengine.control.observation import Observation
from jaxengine.control.spark_map import SparkMap


class MBTState(NamedTuple):
    """`offset` [n_cyl] (deg of spark over the map), `work_mean` [n_cyl] (J, NaN before the
    first), `dither` [2, n_cyl] (of this cycle's and the previous cycle's events), `phase`."""

    offset: Float[Array, " cyl"]
    work_mean: Float[Array, " cyl"]
    dither: Float[Array, "2 cyl"]
    phase: Array


class MBTSeeking(eqx.Module):
    """Extremum-seeking spark control on the observed work (`Observation.work_j`).

    **Fields:** `feedforward` (`SparkMap`), `gain` (deg of spark per unit of normalised slope,
    per cycle), `amplitude_deg` (dither), `mean_constant` (weight of a new value in the slow
    work mean), `period_cycles`, `spark_min_deg`, `spark_max_deg` (static).

    !!! example
        ```python
        import jax.numpy as jnp, jaxengine as je
        smap = je.control.SparkMap(jnp.array([2000.0]), jnp.array([0.4, 1.0]),
                                   jnp.array([[30.0, 22.0]]))
        es = je.control.MBTSeeking(smap, gain=10.0)
        spark, state = es.init(je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.6), 4)
        ```
    """

    feedforward: SparkMap
    gain: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=10.0)
    amplitude_deg: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1.5)
    mean_constant: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.2)
    period_cycles: int = eqx.field(static=True, default=4)
    spark_min_deg: float = eqx.field(static=True, default=-10.0)
    spark_max_deg: float = eqx.field(static=True, default=50.0)

    def _dither(self, phase):
        return self.amplitude_deg * jnp.sin(2 * np.pi * phase / self.period_cycles + np.pi / 4)

    def init(self, op, n_cyl: int):
        d = jnp.full((n_cyl,), self._dither(0))
        spark = jnp.broadcast_to(self.feedforward(op.speed_rpm, op.intake_pressure_bar), (n_cyl,))
        state = MBTState(
            jnp.zeros(n_cyl), jnp.full(n_cyl, jnp.nan), jnp.stack([d, d]), jnp.zeros((), jnp.int32)
        )
        return jnp.clip(spark + d, self.spark_min_deg, self.spark_max_deg), state

    def step(self, obs: Observation, state: MBTState):
        valid = obs.valid
        dither = jnp.where(obs.lag == 1, state.dither[1], state.dither[0])  # the observed event's
        y = obs.work_j
        first = jnp.isnan(state.work_mean)
        mean = jnp.where(first, y, state.work_mean)
        slope = (y - mean) / jnp.maximum(jnp.abs(mean), 1e-9) * dither / self.amplitude_deg
        offset = jnp.where(valid & ~first, state.offset + self.gain * slope, state.offset)
        mean = jnp.where(valid, mean + self.mean_constant * (y - mean), state.work_mean)
        phase = (state.phase + 1) % self.period_cycles
        d = jnp.full_like(offset, self._dither(phase))
        ff = self.feedforward(obs.speed_rpm, obs.intake_pressure_bar)
        lo, hi = self.spark_min_deg, self.spark_max_deg
        offset = jnp.clip(offset, lo - ff, hi - ff)  # no wind-up past the limits
        spark = jnp.clip(ff + offset + d, lo, hi)
        return spark, MBTState(offset, mean, jnp.stack([d, state.dither[0]]), phase)
