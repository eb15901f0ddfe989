"""A map of combustion laws identified on imported real records (design recordings).

`fit.wiebe_map` fits simulated design records on a full speed x intake-pressure grid; real
recordings come as records of several lengths with invalid cycles. Here each grid point is a
group of calibrated records (e.g. the earlier repeats of one fuel and load): every valid cycle of
every group is fitted in one `fit.identify_wiebe` call (from the pressure), each point's burning
cycles averaged (a fitted energy under half the point's median is a misfire or partial burn, not
part of the law), as in `fit.wiebe_map`. The result is a `WiebeMap`, read with `.at`.
"""

import dataclasses

import jax.numpy as jnp
import numpy as np

from .from_pressure import identify_wiebe
from .wiebe_map import WiebeMap


_BURNING_FRACTION = 0.5


@dataclasses.dataclass(frozen=True)
class _Cycles:
    """What `identify_wiebe` reads of a batch of measured cycles."""

    pressure: jnp.ndarray
    crank_angle_deg: jnp.ndarray
    cycle_duration_s: jnp.ndarray


def record_wiebe_map(spec, groups, speed_rpm, intake_pressure_bar, **identify_options):
    """Identify a `WiebeMap` from groups of imported records.

    **Arguments:**
    - `spec`: the engine spec (gas, heat transfer, geometry), as for `fit.identify_wiebe`.
    - `groups`: one list of imported records (`je.io.MeasuredResult`, no entry axis, calibrated)
      per grid point, row-major (speed outer, intake pressure inner): [n_s * n_p].
    - `speed_rpm` [n_s], `intake_pressure_bar` [n_p]: the grid (increasing), e.g. the groups'
      mean speed and `estimators.observer.records.record_intake_pressure`.
    - `identify_options`: passed to `fit.identify_wiebe` (default `twist_rad=None`: rigid).

    **Returns:** a `WiebeMap`.

    **Raises:** `ValueError` when the groups do not match the grid or a group has no valid cycle.

    !!! example
        ```python
        import equinox as eqx, numpy as np, jaxengine as je
        from jaxengine.analysis import synthetic_cycle
        from fit.wiebe.record_map import record_wiebe_map
        th = np.arange(-360.0, 360.0, 1.0)
        rec = je.io.MeasuredResult.empty(n_cycles=2, n_cyl=1, crank_angle_deg=th, n_teeth=4)
        p = np.stack([synthetic_cycle(th, heat_j=h)["pressure"] for h in (240.0, 260.0)])
        rec = eqx.tree_at(lambda r: (r.pressure, r.cycle_valid, r.cycle_duration_s), rec,
                          (p[:, None], np.ones(2, bool), np.full(2, 0.04)))
        # every cycle fitted by fit.identify_wiebe(...): slow
        law = record_wiebe_map(je.presets.get("genset-196"), [[rec]], [3000.0], [0.9],
                               iterations=2)
        law.at(3000.0, 0.9).energy_j.shape          # (1,)
        ```
    """
    s = np.asarray(speed_rpm, np.float64).reshape(-1)
    p = np.asarray(intake_pressure_bar, np.float64).reshape(-1)
    for name, g in (("speed_rpm", s), ("intake_pressure_bar", p)):
        if g.size < 1 or np.any(np.diff(g) <= 0):
            raise ValueError(f"record_wiebe_map: {name} must be increasing, got {g.tolist()}")
    if len(groups) != s.size * p.size:
        raise ValueError(
            f"record_wiebe_map: {len(groups)} groups of records for a grid of {s.size} x "
            f"{p.size}; give one group per grid point, speed outer, intake pressure inner"
        )
    grid = np.asarray(groups[0][0].crank_angle_deg, np.float64)
    pressure, duration, point = [], [], []
    for k, group in enumerate(groups):
        n0 = len(point)
        for r in group:
            if not np.allclose(np.asarray(r.crank_angle_deg), grid):
                raise ValueError("record_wiebe_map: the records have different crank-angle grids")
            pr = np.asarray(r.pressure, np.float64)
            keep = np.asarray(r.cycle_valid, bool) & np.all(np.isfinite(pr), axis=(1, 2))
            pressure.append(pr[keep])
            duration.append(np.asarray(r.cycle_duration_s, np.float64)[keep])
            point += [k] * int(keep.sum())
        if len(point) == n0:
            raise ValueError(f"record_wiebe_map: group {k} has no valid calibrated cycle")
    cycles = _Cycles(
        pressure=jnp.asarray(np.concatenate(pressure))[None],
        crank_angle_deg=jnp.asarray(grid),
        cycle_duration_s=jnp.asarray(np.concatenate(duration))[None],
    )
    identify_options.setdefault("twist_rad", None)
    w = identify_wiebe(spec, cycles, **identify_options).wiebe
    point = np.asarray(point)
    names = ("start_deg", "duration_deg", "m", "energy_j")
    values = {n: np.asarray(getattr(w, n), np.float64)[0] for n in names}  # [N, n_cyl]
    finite = np.all([np.isfinite(v) for v in values.values()], axis=0)
    tables = {n: np.zeros((len(groups), values[n].shape[-1])) for n in names}
    for k in range(len(groups)):
        e = values["energy_j"][point == k]
        burning = (e >= _BURNING_FRACTION * np.nanmedian(e, axis=0)) & finite[point == k]
        if not burning.any(axis=0).all():
            raise ValueError(f"record_wiebe_map: no burning cycle fitted in group {k}")
        for n in names:
            x = np.where(burning, values[n][point == k], 0.0)
            tables[n][k] = x.sum(0) / burning.sum(0)
    fields = {n: jnp.asarray(t.reshape(s.size, p.size, -1)) for n, t in tables.items()}
    return WiebeMap(speed_rpm=jnp.asarray(s), intake_pressure_bar=jnp.asarray(p), **fields)
