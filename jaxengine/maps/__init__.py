"""Operating maps: grids, Latin hypercubes, schedules, targeting, and running them in batches.

!!! example
    ```python
    import jax, jaxengine as je
    spec = je.presets.get("dmb-i4")
    ops = je.maps.grid(speed_rpm=[1500, 2500], intake_pressure_bar=[0.6, 0.9])
    res, sensors = je.maps.run(spec, ops, n_cycles=2, seed=0, batch_size=64)
    ```
"""

from ._batch import (
    BUCKETS as BUCKETS,
    LANES as LANES,
    SENSOR_STREAM as SENSOR_STREAM,
    dispatch_batch as dispatch_batch,
    iterate_batches as iterate_batches,
    lane_width as lane_width,
    op_key as op_key,
    op_keys as op_keys,
    run as run,
    simulate_batch as simulate_batch,
)
from ._design import (
    concat as concat,
    grid as grid,
    index as index,
    latin_hypercube as latin_hypercube,
    n_points as n_points,
)
from ._mapfile import MapFile as MapFile, load_map as load_map, parse_map as parse_map
from ._program import StoredProgram as StoredProgram
from ._schedule import (
    hold as hold,
    ramp as ramp,
    schedule as schedule,
    simulate_schedule as simulate_schedule,
)
from ._sensors import DatasetSensors as DatasetSensors
from ._step_rule import STEP_BANDS as STEP_BANDS, step_for as step_for, step_groups as step_groups
from ._targeting import (
    QUANTITIES as QUANTITIES,
    VARIABLES as VARIABLES,
    Target as Target,
    solve_target as solve_target,
    solve_targets as solve_targets,
)
