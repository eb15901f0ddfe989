"""Transients for tuning and scoring spark loops: speed and load ramps and the disturbances
that move the burn away from what the spark map was calibrated on (a faster-burning fuel, an
intake-temperature step, a drifting injector).

Each is `n_cycles` long: steady for `onset` cycles, a linear change over `ramp` cycles, then
steady; scores count from `settle_from`, 15 cycles after the change ends.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je


class Transient(NamedTuple):
    """One transient: `name`, `schedule` (`OperatingPoint` [n_cycles]), `burn_rate_factor`
    [n_cycles] (> 1 burns faster), `settle_from` (first settled cycle)."""

    name: str
    schedule: je.OperatingPoint
    burn_rate_factor: np.ndarray
    settle_from: int


def _profile(a, b, n_cycles, onset, ramp):
    k = np.arange(n_cycles)
    t = np.clip((k - onset) / max(ramp, 1), 0.0, 1.0)
    return a + (b - a) * t


def transient(
    name: str,
    *,
    n_cycles: int = 40,
    onset: int = 5,
    ramp: int = 8,
    speed_rpm=(2000.0, 2000.0),
    intake_pressure_bar=(0.6, 0.6),
    intake_temperature_k=(308.0, 308.0),
    afr=(14.7, 14.7),
    burn_rate_factor=(1.0, 1.0),
) -> Transient:
    """A `Transient` whose fields go linearly from the first to the second value of each pair.

    !!! example
        ```python
        from fit.control import transient
        t = transient("ethanol", burn_rate_factor=(1.0, 1.25))
        t.schedule.speed_rpm.shape, t.settle_from   # (40,) 28
        ```
    """
    prof = lambda pair: _profile(float(pair[0]), float(pair[1]), n_cycles, onset, ramp)
    sched = je.OperatingPoint(
        speed_rpm=jnp.asarray(prof(speed_rpm)),
        intake_pressure_bar=jnp.asarray(prof(intake_pressure_bar)),
        intake_temperature_k=jnp.asarray(prof(intake_temperature_k)),
        afr=jnp.asarray(prof(afr)),
        spark_advance_deg=jnp.zeros(n_cycles),  # the controller's
    )
    sched = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_cycles,)), sched)
    return Transient(name, sched, prof(burn_rate_factor), min(onset + ramp + 15, n_cycles - 1))


def training_transients(n_cycles: int = 40) -> list[Transient]:
    """The five transients gains are tuned on (dmb-i4's range)."""
    t = lambda name, **kw: transient(name, n_cycles=n_cycles, **kw)
    return [
        t("load ramp up", intake_pressure_bar=(0.4, 0.9)),
        t("speed ramp up", speed_rpm=(1500.0, 2500.0)),
        t("faster fuel", burn_rate_factor=(1.0, 1.25)),
        t("intake warms", intake_temperature_k=(308.0, 345.0), intake_pressure_bar=(0.7, 0.7)),
        t("injector lean drift", afr=(14.7, 16.0)),
    ]


def held_out_transients(n_cycles: int = 40) -> list[Transient]:
    """Five other transients, never used for tuning: other points, sizes and directions."""
    t = lambda name, **kw: transient(name, n_cycles=n_cycles, **kw)
    return [
        t("load ramp down", speed_rpm=(2500.0, 2500.0), intake_pressure_bar=(0.9, 0.5)),
        t("speed ramp down", speed_rpm=(2800.0, 1800.0), intake_pressure_bar=(0.8, 0.8)),
        t(
            "ethanol blend at low load",
            speed_rpm=(1800.0, 1800.0),
            intake_pressure_bar=(0.5, 0.5),
            burn_rate_factor=(1.0, 1.35),
        ),
        t(
            "intake cools",
            speed_rpm=(2200.0, 2200.0),
            intake_pressure_bar=(0.5, 0.5),
            intake_temperature_k=(320.0, 290.0),
        ),
        t(
            "rich drift, faster fuel",
            intake_pressure_bar=(0.8, 0.8),
            afr=(14.7, 13.6),
            burn_rate_factor=(1.0, 1.15),
        ),
    ]


def stack(transients: list[Transient]):
    """(schedules, burn_rate_factors): the transients stacked on a leading batch axis."""
    if len({int(t.burn_rate_factor.shape[0]) for t in transients}) != 1:
        raise ValueError("stack: every transient needs the same n_cycles")
    sched = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[t.schedule for t in transients])
    return sched, jnp.asarray(np.stack([t.burn_rate_factor for t in transients]))
