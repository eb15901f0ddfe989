"""`ClosedLoop`: the cycle hook (`jaxengine.simulator.cycle_hook`) that closes a spark loop.

Before each cycle it sets the spark the controller chose; after it, it cuts each cylinder's
latest closed window from the last two cycles' signals, asks the observation function for an
`Observation` and the controller for the next spark. In the warm-up it only follows the signals.
"""

from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxengine.control.observation import CycleSignals
from jaxengine.physics.combustion import Wiebe


class LoopState(NamedTuple):
    """The hook's carry: the controller's state, the spark of the next cycle [n_cyl], the
    previous cycle's pressure [S, n_cyl] and sensor speed [S], its combustion laws, the firing
    angles [n_cyl] and the recorded-cycle counter."""

    controller: Any
    spark: Float[Array, " cyl"]
    pressure_prev: Float[Array, "samples cyl"]
    omega_prev: Float[Array, " samples"]
    wiebe_prev: Wiebe
    firing_deg: Float[Array, " cyl"]
    cycle: Array


class ClosedLoop(eqx.Module):
    """The hook: `controller` (`init(op, n_cyl)`, `step(observation, state)`), `observe`
    (`CycleSignals` -> `Observation`), `burn_rate_factor` ([n_cycles] or None: a disturbance
    that divides the flame development and burn duration, > 1 burns faster), the sensor mass,
    the output step (deg) and the analysis window (own deg)."""

    controller: eqx.Module
    observe: Callable
    burn_rate_factor: Array | None
    sensor_mass: int = eqx.field(static=True)
    output_step_deg: float = eqx.field(static=True)
    window: tuple[float, float] = eqx.field(static=True, default=(-90.0, 130.0))

    def window_deg(self):
        lo, hi = self.window
        n = int(round((hi - lo) / self.output_step_deg)) + 1
        return lo + self.output_step_deg * np.arange(n)

    def init(self, spec, op, n_out: int) -> LoopState:
        n_cyl = spec.n_cylinders
        spark, state = self.controller.init(op, n_cyl)
        zeros, ones = jnp.zeros((n_cyl,)), jnp.ones((n_cyl,))
        w = Wiebe(zeros, 50 * ones, 2 * ones, zeros, zeros, 10 * ones, 2 * ones, ones)
        return LoopState(
            state,
            jnp.asarray(spark, float),
            jnp.zeros((n_out, n_cyl)),
            jnp.zeros((n_out,)),
            w,
            jnp.asarray(spec.geometry.firing_angles_deg, float),
            jnp.zeros((), jnp.int32),
        )

    def actuate(self, op_k, s: LoopState):
        return eqx.tree_at(lambda o: o.spark_advance_deg, op_k, s.spark)

    def combustion(self, w: Wiebe, s: LoopState) -> Wiebe:
        if self.burn_rate_factor is None:
            return w
        f = self.burn_rate_factor[jnp.clip(s.cycle, 0, self.burn_rate_factor.shape[0] - 1)]
        development = w.start_deg + s.spark  # the flame development, deg
        return eqx.tree_at(
            lambda t: (t.start_deg, t.duration_deg),
            w,
            (-s.spark + development / f, w.duration_deg / f),
        )

    def update(self, s: LoopState, rec, recording):
        n_out = rec.pressure.shape[0]
        step = self.output_step_deg
        window = self.window_deg()
        pressure2 = jnp.concatenate([s.pressure_prev, rec.pressure], axis=0)
        omega2 = jnp.concatenate([s.omega_prev, rec.omega[:, self.sensor_mass]], axis=0)
        # An event whose window ends past this cycle's last sample is read one cycle later.
        lag = (s.firing_deg + window[-1] > 360.0 - step).astype(jnp.int32)
        tdc = s.firing_deg - 720.0 * lag  # deg on this cycle's axis
        start = jnp.round((tdc + window[0] + 1080.0) / step).astype(jnp.int32)
        idx = start[:, None] + jnp.arange(window.size)[None, :]  # [n_cyl, W]
        pressure = pressure2[idx, jnp.arange(idx.shape[0])[:, None]]
        events = jax.tree_util.tree_map(
            lambda a, b: jnp.where(lag == 1, a, b), s.wiebe_prev, rec.wiebe
        )
        signals = CycleSignals(
            window_deg=window,
            pressure=pressure,
            wiebe=events,
            lag=lag,
            omega=omega2,
            crank_angle_deg=-1080.0 + step * np.arange(2 * n_out),
            speed_rpm=120.0 / rec.duration_s,
            intake_pressure_bar=jnp.asarray(rec.op.intake_pressure_bar, float),
        )
        obs = self.observe(signals)
        spark_new, ctrl_new = self.controller.step(obs, s.controller)
        keep = lambda new, old: jax.tree_util.tree_map(
            lambda a, b: jnp.where(recording, a, b), new, old
        )
        state = LoopState(
            keep(ctrl_new, s.controller),
            keep(spark_new, s.spark),
            rec.pressure,
            rec.omega[:, self.sensor_mass],
            rec.wiebe,
            s.firing_deg,
            s.cycle + recording.astype(jnp.int32),
        )
        return state, (s.spark, obs.mfb50_deg, obs.valid, obs.work_j, lag)
