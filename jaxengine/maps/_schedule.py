"""Per-cycle schedules of operating points, for transients: holds, speed and load ramps, steps."""

import jax
import jax.numpy as jnp
import numpy as np

from .._operating_point import OPERATING_POINT_FIELDS, OperatingPoint, check_operating_point
from ._batch import SENSOR_STREAM
from ._design import concat, n_points


def hold(op: OperatingPoint, n_cycles: int) -> OperatingPoint:
    """`op` repeated for `n_cycles` cycles: a schedule with a leading `[n_cycles]` axis."""
    if int(n_cycles) < 1:
        raise ValueError(f"hold needs n_cycles >= 1, got {n_cycles}.")
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (int(n_cycles),)), op)


def ramp(start: OperatingPoint, end: OperatingPoint, n_cycles: int) -> OperatingPoint:
    """A linear ramp of every field from `start` (first cycle) to `end` (last cycle).

    `vis` switches (at the ramp's midpoint) rather than taking values between 0 and 1.

    !!! example
        ```python
        up = je.maps.ramp(je.OperatingPoint(speed_rpm=1500.0, intake_pressure_bar=0.4),
                          je.OperatingPoint(speed_rpm=3000.0, intake_pressure_bar=0.9), 40)
        sched = je.maps.schedule(up, je.maps.hold(je.maps.index(up, -1), 20))
        ```
    """
    n = int(n_cycles)
    if n < 2:
        raise ValueError(f"ramp needs n_cycles >= 2 (its two ends), got {n_cycles}.")
    s = np.linspace(0.0, 1.0, n)
    cols = {}
    for k in OPERATING_POINT_FIELDS:
        a, b = float(getattr(start, k)), float(getattr(end, k))
        cols[k] = np.where(s < 0.5, a, b) if k == "vis" else a + (b - a) * s
    return OperatingPoint(**cols)


def schedule(*parts: OperatingPoint) -> OperatingPoint:
    """Join schedule parts (holds, ramps, single points) cycle after cycle."""
    return concat(*parts)


def simulate_schedule(
    spec, sched: OperatingPoint, *, key: jax.Array, warmup_cycles: int = 3, sensors=None, **options
):
    """Simulate a per-cycle schedule: cycle `c` runs at `sched[c]`, keyed `fold_in(key, c)`.

    `je.simulate` holds one operating point per call, so this is the quasi-steady transient:
    each cycle starts from its own point's periodic state (after `warmup_cycles`), the way a slow
    ramp behaves, but without the carried-over crank-speed and manifold dynamics of a fast one.

    **Returns:** `(result, sensor_outputs)` with a leading `[n_cycles]` axis, each cycle's own
    `[1, ...]` cycle axis squeezed away.
    """
    check_operating_point(sched)
    n = n_points(sched)
    import jaxengine as je

    def one(op, k):
        res = je.simulate(spec, op, n_cycles=1, key=k, warmup_cycles=warmup_cycles, **options)
        out = sensors(res, jax.random.fold_in(k, SENSOR_STREAM)) if sensors is not None else {}
        return res, out

    keys = jax.vmap(lambda c: jax.random.fold_in(key, c))(jnp.arange(n, dtype=jnp.uint32))
    return jax.jit(jax.vmap(one))(jax.tree.map(jnp.atleast_1d, sched), keys)
