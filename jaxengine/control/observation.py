"""What a closed-loop controller sees after each cycle, and the two reference sensors.

After every cycle the loop hands the observation function a `CycleSignals`: for each cylinder the
latest combustion whose analysis window has closed (own angles `window_deg`, default -90..130 deg
after firing TDC), so an ECU-like causal delay follows from the firing order: a cylinder whose
window ends after this cycle's end is observed one cycle later. The observation function returns
an `Observation` (MFB50 estimate, validity, and what an ECU reads: speed and manifold pressure).
"""

import math
from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jaxengine.analysis import rassweiler_whitrow
from jaxengine.physics import kinematics
from jaxengine.physics.combustion import Wiebe


class CycleSignals(NamedTuple):
    """The signals of the latest closed window of each cylinder, and the last two cycles' speed.

    **Fields:**
    - `window_deg` [W]: own angles after firing TDC (deg); `pressure` [n_cyl, W] (Pa) on them.
    - `wiebe`: the true combustion laws of those events (the ideal sensor reads them).
    - `lag` [n_cyl]: 0 where the event is this cycle's, 1 where it is the previous cycle's.
    - `omega` [2 S] (rad/s) of the sensor mass over the previous and this cycle, on
      `crank_angle_deg` [2 S] = -1080 .. 360 deg of cylinder 1's axis.
    - `speed_rpm`: this cycle's mean speed; `intake_pressure_bar`: the manifold pressure.
    """

    window_deg: Float[Array, " window"]
    pressure: Float[Array, "cyl window"]
    wiebe: Wiebe
    lag: Array
    omega: Float[Array, " samples2"]
    crank_angle_deg: Float[Array, " samples2"]
    speed_rpm: Float[Array, ""]
    intake_pressure_bar: Float[Array, ""]


class Observation(NamedTuple):
    """What the controller gets per cycle.

    **Fields:** `mfb50_deg` [n_cyl] (deg after firing TDC; any value where not `valid`);
    `valid` [n_cyl] (False for a misfire or an estimate outside the sensor's region: the
    controller must not learn from it); `work_j` [n_cyl] (the indicated work estimate, J, for
    MBT seeking); `speed_rpm`, `intake_pressure_bar`: the ECU's readings for the feed-forward;
    `lag` [n_cyl]: cycles between the observed event and this one (0 or 1, `CycleSignals`).
    """

    mfb50_deg: Float[Array, " cyl"]
    valid: Bool[Array, " cyl"]
    work_j: Float[Array, " cyl"]
    speed_rpm: Float[Array, ""]
    intake_pressure_bar: Float[Array, ""]
    lag: Array


def wiebe_mfb50(w: Wiebe, a: float):
    """MFB50 (deg after firing TDC) of a single Wiebe law, in closed form (differentiable):
    x_b = 1 - exp(-a u^(m+1)) = 0.5 at u = (ln 2 / a)^(1/(m+1)). NaN where the burn stops
    below half (`burn_limit` < 0.5)."""
    u = (math.log(2.0) / a) ** (1.0 / (w.m + 1.0))
    return jnp.where(w.burn_limit > 0.5, w.start_deg + w.duration_deg * u, jnp.nan)


def window_work(geometry, s: CycleSignals):
    """p dV of each cylinder over the window (J) [n_cyl], trapezoidal: the high-pressure
    loop's work, the torque measure an MBT search climbs."""
    volume = kinematics.chamber(geometry, s.window_deg).volume
    dv = jnp.diff(volume)
    return jnp.sum(0.5 * (s.pressure[:, 1:] + s.pressure[:, :-1]) * dv, axis=-1)


class IdealSensor(eqx.Module):
    """The ideal MFB50 sensor: the true MFB50 of each event (from its combustion law), valid
    wherever the cylinder burned past half; the work from the true pressure. The reference a
    virtual sensor is judged against. Build it with `ideal_sensor(spec)`."""

    geometry: object
    wiebe_a: float = eqx.field(static=True)

    def __call__(self, s: CycleSignals) -> Observation:
        mfb50 = wiebe_mfb50(s.wiebe, self.wiebe_a)
        valid = jnp.isfinite(mfb50)
        work = window_work(self.geometry, s)
        return Observation(
            jnp.where(valid, mfb50, 0.0), valid, work, s.speed_rpm, s.intake_pressure_bar, s.lag
        )


class PressureSensor(eqx.Module):
    """The cylinder-pressure sensor: Rassweiler-Withrow MFB50 (`je.analysis.rassweiler_whitrow`)
    on each cylinder's pressure over the window; invalid where R&W finds no combustion. Build
    it with `pressure_sensor(spec)`."""

    geometry: object

    def __call__(self, s: CycleSignals) -> Observation:
        volume = kinematics.chamber(self.geometry, s.window_deg).volume
        rw = rassweiler_whitrow(s.pressure, volume, s.window_deg, region_deg=(-90.0, 130.0))
        valid = jnp.isfinite(rw.mfb50_deg) & ~rw.misfire
        mfb50 = jnp.where(valid, rw.mfb50_deg, 0.0)
        work = window_work(self.geometry, s)
        return Observation(mfb50, valid, work, s.speed_rpm, s.intake_pressure_bar, s.lag)


def ideal_sensor(spec) -> IdealSensor:
    """The ideal MFB50 sensor of `spec` (`IdealSensor`).

    !!! example
        ```python
        import jaxengine as je
        observe = je.control.ideal_sensor(je.presets.get("dmb-i4"))
        ```
    """
    return IdealSensor(spec.geometry, float(spec.combustion.wiebe_a))


def pressure_sensor(spec) -> PressureSensor:
    """The cylinder-pressure MFB50 sensor of `spec` (`PressureSensor`).

    !!! example
        ```python
        import jaxengine as je
        observe = je.control.pressure_sensor(je.presets.get("dmb-i4"))
        ```
    """
    return PressureSensor(spec.geometry)
