"""A synthetic result with a known, analytic angle-time relation (for examples and tests).

The sensor mass turns as theta(t) = w0 t + sum_j A_j / o_j sin(o_j w0 t + phi_j) (degrees
from -360 at t = 0), i.e. omega(t) = w0 (1 + sum_j A_j cos(o_j w0 t + phi_j)) with engine
orders o_j.
The grid ("flywheel") angle lags it by a small twist. Everything is solved in float64 numpy, so
`exact_edge_times` gives reference edge times to ~1e-13 s.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float


# A single-cylinder-like ripple: the fundamental of a 4-stroke (order 0.5) and its harmonics, with a
# sharp rise after firing; scaled so that max |omega / w0 - 1| equals `ripple`.
_SINGLE_CYL_ORDERS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
_SINGLE_CYL_AMPS = (1.0, 0.7, 0.45, 0.3, 0.18, 0.1)
_SINGLE_CYL_PHASES = (-1.2, -2.3, 2.9, 1.7, 0.6, -0.5)


class SyntheticResult(eqx.Module):
    """The fields of a `je.simulate` result that the sensor models read (one operating point)."""

    crank_angle_deg: Float[Array, " samples"] = eqx.field(converter=jnp.asarray)
    sensor_angle_deg: Float[Array, "cycles samples"] = eqx.field(converter=jnp.asarray)
    time: Float[Array, "cycles samples"] = eqx.field(converter=jnp.asarray)
    omega: Float[Array, "cycles samples"] = eqx.field(converter=jnp.asarray)
    cycle_duration_s: Float[Array, " cycles"] = eqx.field(converter=jnp.asarray)
    cycle_start_s: Float[Array, " cycles"] = eqx.field(converter=jnp.asarray)
    pressure: Float[Array, "cycles cyl samples"] = eqx.field(converter=jnp.asarray)
    temperature: Float[Array, "cycles cyl samples"] = eqx.field(converter=jnp.asarray)
    cylinder_phase_deg: Float[Array, " cyl"] = eqx.field(converter=jnp.asarray)


class _Motion:
    def __init__(self, speed_rpm, ripple, orders, amps, phases, twist_deg):
        self.w0 = speed_rpm * 2 * np.pi / 60.0
        a = np.asarray(amps, dtype=np.float64)
        self.o = np.asarray(orders, dtype=np.float64)
        self.ph = np.asarray(phases, dtype=np.float64)
        if ripple and a.size:
            tt = np.linspace(0.0, 4 * np.pi / self.w0, 20001)
            shape = np.sum(
                a[:, None] * np.cos(self.o[:, None] * self.w0 * tt + self.ph[:, None]), 0
            )
            a = a * ripple / np.max(np.abs(shape))
        else:
            a = a * 0.0
        self.a = a
        self.twist = np.deg2rad(twist_deg)

    def theta(self, t):  # sensor-mass angle, rad from -360 deg at t = 0
        t = np.asarray(t, dtype=np.float64)
        s = (
            np.sum(
                (self.a / self.o)[:, None]
                * (
                    np.sin(self.o[:, None] * self.w0 * t.ravel() + self.ph[:, None])
                    - np.sin(self.ph)[:, None]
                ),
                0,
            ).reshape(t.shape)
            if self.a.size
            else 0.0
        )
        return -2 * np.pi + self.w0 * t + s

    def omega(self, t):
        t = np.asarray(t, dtype=np.float64)
        s = (
            np.sum(
                self.a[:, None] * np.cos(self.o[:, None] * self.w0 * t.ravel() + self.ph[:, None]),
                0,
            ).reshape(t.shape)
            if self.a.size
            else 0.0
        )
        return self.w0 * (1.0 + s)

    def twist_at(self, t):
        return self.twist * np.sin(2 * self.w0 * np.asarray(t, dtype=np.float64))

    def twist_rate(self, t):
        return 2 * self.w0 * self.twist * np.cos(2 * self.w0 * np.asarray(t, dtype=np.float64))

    def solve(self, angle_rad, grid=False):
        """Time at which the sensor (or, grid=True, the grid) angle reaches angle_rad (Newton)."""
        target = np.asarray(angle_rad, dtype=np.float64)
        t = (target + 2 * np.pi) / self.w0
        for _ in range(50):
            f = self.theta(t) - target
            fp = self.omega(t)
            if grid:
                f = f - self.twist_at(t)
                fp = fp - self.twist_rate(t)
            step = f / fp
            t = t - step
            if np.max(np.abs(step)) < 1e-15:
                break
        return t


def _motion(speed_rpm, ripple, ripple_orders, ripple_amplitudes, twist_deg):
    if ripple_orders is None:
        orders, amps, phases = _SINGLE_CYL_ORDERS, _SINGLE_CYL_AMPS, _SINGLE_CYL_PHASES
    else:
        orders = tuple(ripple_orders)
        amps = tuple(ripple_amplitudes) if ripple_amplitudes is not None else (1.0,) * len(orders)
        phases = _SINGLE_CYL_PHASES[: len(orders)] + (0.0,) * max(0, len(orders) - 6)
    return _Motion(speed_rpm, ripple, orders, amps, phases, twist_deg)


def synthetic_result(
    speed_rpm: float = 1500.0,
    *,
    ripple: float = 0.0,
    ripple_orders=None,
    ripple_amplitudes=None,
    twist_deg: float = 0.2,
    n_cycles: int = 4,
    output_step_deg: float = 1.0,
    n_cylinders: int = 1,
    dtype=None,
) -> SyntheticResult:
    """A result-like module with an analytic angle-time relation, for sensor tests and examples.

    **Arguments:**
    - `speed_rpm`: mean speed (rev/min).
    - `ripple`: peak relative speed ripple, max |omega/w0 - 1| (0.15 is a single cylinder at full
      load and low speed).
    - `ripple_orders`, `ripple_amplitudes`: engine orders and relative weights of the ripple; the
      default is a single-cylinder-like mix of orders 0.5..3.
    - `twist_deg`: amplitude of the sensor mass's twist over the grid angle (deg, order 2).
    - `n_cycles`, `output_step_deg`, `n_cylinders`: shapes; cylinders fire evenly.

    Pressure is a polytropic compression with a Gaussian combustion bump on each cylinder's own
    axis, temperature follows from it; both are for transducer tests, not physics.

    !!! example
        ```python
        from jaxengine.sensors import synthetic_result
        res = synthetic_result(speed_rpm=600.0, ripple=0.15, n_cycles=3)
        res.sensor_angle_deg.shape, res.time.shape          # (3, 720), (3, 720)
        ```
    """
    m = _motion(speed_rpm, ripple, ripple_orders, ripple_amplitudes, twist_deg)
    n_s = int(round(720.0 / output_step_deg))
    grid = -360.0 + output_step_deg * np.arange(n_s)
    glob = grid[None, :] + 720.0 * np.arange(n_cycles)[:, None]
    t_abs = m.solve(np.deg2rad(glob), grid=True)
    starts = m.solve(np.deg2rad(-360.0 + 720.0 * np.arange(n_cycles + 1)), grid=True)
    sensor = np.rad2deg(m.theta(t_abs)) + 0.0 * glob
    omega = m.omega(t_abs)
    # Toy cylinder pressure on each cylinder's own axis: compression and a combustion bump.
    vol = 1.0 + 9.0 * (1.0 - np.cos(np.deg2rad(grid))) / 2.0
    motored = 0.9e5 * (10.0 / vol) ** 1.32
    burn = 40e5 * np.exp(-0.5 * ((grid - 12.0) / 12.0) ** 2)
    p1 = motored + burn
    p = np.broadcast_to(p1, (n_cycles, n_cylinders, n_s)).copy()
    temp = 300.0 * (p / 0.9e5) * (vol / 10.0)
    dt = dtype or jnp.result_type(float)
    return SyntheticResult(
        crank_angle_deg=jnp.asarray(grid, dt),
        sensor_angle_deg=jnp.asarray(sensor, dt),
        time=jnp.asarray(t_abs - starts[:-1, None], dt),
        omega=jnp.asarray(omega, dt),
        cycle_duration_s=jnp.asarray(np.diff(starts), dt),
        cycle_start_s=jnp.asarray(starts[:-1] - starts[0], dt),
        pressure=jnp.asarray(p, dt),
        temperature=jnp.asarray(temp, dt),
        cylinder_phase_deg=jnp.asarray(720.0 * np.arange(n_cylinders) / n_cylinders, dt),
    )


def exact_edge_times(
    angles_deg,
    speed_rpm: float = 1500.0,
    *,
    ripple: float = 0.0,
    ripple_orders=None,
    ripple_amplitudes=None,
    twist_deg: float = 0.2,
) -> np.ndarray:
    """Exact float64 times (s from the record start) at which the sensor mass of
    `synthetic_result(...)` with the same arguments reaches the absolute angles `angles_deg`
    (deg, cylinder-1 axis, counting on over cycles: cycle k spans [-360, 360) + 720 k).

    !!! example
        ```python
        import jaxengine as je
        from jaxengine.sensors import exact_edge_times, synthetic_result
        res = synthetic_result(900.0, ripple=0.1, n_cycles=2)
        tt = je.sensors.toothed_wheel(res, timer_hz=None)
        ref = exact_edge_times(tt.tooth_angle_deg + 720 * tt.tooth_cycle, 900.0, ripple=0.1)
        abs(tt.tooth_time - ref).max()                       # ~1e-12 s in float64
        ```
    """
    m = _motion(speed_rpm, ripple, ripple_orders, ripple_amplitudes, twist_deg)
    t0 = m.solve(np.deg2rad(-360.0), grid=True)
    return m.solve(np.deg2rad(np.asarray(angles_deg, dtype=np.float64))) - t0
