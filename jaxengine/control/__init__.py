"""Closed-loop spark control: controllers, sensors and the loop simulation.

- `closed_loop`: `simulate_closed_loop`, the engine, a sensor and a controller in one scan.
- `observation`: what a controller sees (`CycleSignals`, `Observation`) and the ideal and
  cylinder-pressure reference sensors.
- `spark_map`: the open-loop spark map and its calibration.
- `pi`: the open-loop map controller and the per-cylinder PI on MFB50.
- `mbt_seeking`: extremum seeking of the best spark on the work estimate.
- `scores`: tracking, spark activity and efficiency of a run.
"""

from .closed_loop import (
    LOOP_MESSAGES as LOOP_MESSAGES,
    ClosedLoopResult as ClosedLoopResult,
    simulate_closed_loop as simulate_closed_loop,
)
from .mbt_seeking import MBTSeeking as MBTSeeking, MBTState as MBTState
from .observation import (
    CycleSignals as CycleSignals,
    IdealSensor as IdealSensor,
    Observation as Observation,
    PressureSensor as PressureSensor,
    ideal_sensor as ideal_sensor,
    pressure_sensor as pressure_sensor,
    wiebe_mfb50 as wiebe_mfb50,
    window_work as window_work,
)
from .pi import MFB50PI as MFB50PI, OpenLoopMap as OpenLoopMap, PIState as PIState
from .scores import loop_scores as loop_scores, trailing_mean as trailing_mean
from .spark_map import SparkMap as SparkMap, calibrate_spark_map as calibrate_spark_map
