"""The open-loop spark map: spark advance over speed and manifold pressure, as an ECU holds it.

`calibrate_spark_map` calibrates it as a bench would: at each grid point the engine runs at a
guessed spark, the mean MFB50 is measured and the spark moved by the miss (MFB50 moves about
one degree per degree of spark), twice. A map so made is right at the calibration's fuel,
intake temperature and injector; the closed loop corrects what moves away from them.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxengine.simulator import OperatingPoint, simulate


class SparkMap(eqx.Module):
    """Spark advance (deg before firing TDC) on a speed x manifold-pressure grid, bilinear and
    held constant beyond the grid's edges.

    **Fields:** `speed_rpm` [Ns], `intake_pressure_bar` [Np] (increasing), `spark_deg` [Ns, Np].

    !!! example
        ```python
        import jax.numpy as jnp, jaxengine as je
        smap = je.control.SparkMap(jnp.array([1000.0, 3000.0]), jnp.array([0.4, 1.0]),
                                   jnp.array([[20.0, 14.0], [32.0, 24.0]]))
        float(smap(2000.0, 0.7))   # 22.5
        ```
    """

    speed_rpm: Float[Array, " ns"]
    intake_pressure_bar: Float[Array, " np"]
    spark_deg: Float[Array, "ns np"]

    def __call__(self, speed_rpm, intake_pressure_bar):
        """Spark advance (deg) at one speed (rev/min) and manifold pressure (bar)."""

        def weights(grid, x):
            n = grid.shape[0]
            if n == 1:  # a single grid line: constant along this axis
                return 0, 0, 0.0
            x = jnp.clip(x, grid[0], grid[-1])
            i = jnp.clip(jnp.searchsorted(grid, x) - 1, 0, n - 2)
            return i, i + 1, (x - grid[i]) / (grid[i + 1] - grid[i])

        i0, i1, t = weights(self.speed_rpm, speed_rpm)
        j0, j1, u = weights(self.intake_pressure_bar, intake_pressure_bar)
        s = self.spark_deg
        return (1 - t) * ((1 - u) * s[i0, j0] + u * s[i0, j1]) + t * (
            (1 - u) * s[i1, j0] + u * s[i1, j1]
        )


def calibrate_spark_map(
    spec,
    speeds_rpm,
    intake_pressures_bar,
    *,
    target_mfb50_deg: float = 8.0,
    key,
    n_cycles: int = 20,
    iterations: int = 2,
    step_deg: float = 1.0,
    base: OperatingPoint | None = None,
) -> SparkMap:
    """A `SparkMap` whose spark puts the mean MFB50 at `target_mfb50_deg` at every grid point.

    `base` gives the other operating-point fields (intake temperature, mixture; default the
    `OperatingPoint` defaults); each grid point runs `n_cycles` cycles per iteration.

    !!! example
        ```python
        import jax, jaxengine as je
        smap = je.control.calibrate_spark_map(je.presets.get("dmb-i4"), [2000.0], [0.5, 0.9],
                                              key=jax.random.key(0), n_cycles=4, iterations=1)
        smap.spark_deg.shape   # (1, 2)
        ```
    """
    speeds = np.asarray(speeds_rpm, dtype=float)
    pressures = np.asarray(intake_pressures_bar, dtype=float)
    if speeds.ndim != 1 or pressures.ndim != 1 or speeds.size < 1 or pressures.size < 1:
        raise ValueError("calibrate_spark_map: speeds_rpm and intake_pressures_bar are 1-D grids")
    base = OperatingPoint() if base is None else base
    s_grid, p_grid = np.meshgrid(speeds, pressures, indexing="ij")
    spark = np.full(s_grid.shape, 25.0)
    keys = jax.random.split(key, s_grid.size)

    @jax.jit
    def mean_mfb50(spark_flat):
        ops = eqx.tree_at(
            lambda o: (o.speed_rpm, o.intake_pressure_bar, o.spark_advance_deg),
            jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (s_grid.size,)), base),
            (jnp.asarray(s_grid.ravel()), jnp.asarray(p_grid.ravel()), spark_flat),
        )
        run = lambda o, k: simulate(spec, o, n_cycles=n_cycles, key=k, step_deg=step_deg)
        res = jax.vmap(run)(ops, keys)
        return jnp.nanmean(res.mfb50_deg, axis=(1, 2))

    for _ in range(int(iterations)):
        miss = np.asarray(mean_mfb50(jnp.asarray(spark.ravel()))).reshape(s_grid.shape)
        spark = spark + (miss - target_mfb50_deg)  # later than the target: more advance
    return SparkMap(jnp.asarray(speeds), jnp.asarray(pressures), jnp.asarray(spark))
