"""MFB50 virtual sensor (paper 002): synthetic torque, LOLIMOT, sensor, data, model file."""

from .data import (
    bench_mfb50 as bench_mfb50,
    dataset_arrays as dataset_arrays,
    measured_speed as measured_speed,
)
from .lolimot import Lolimot as Lolimot
from .loop_sensor import (
    LoopMFB50Sensor as LoopMFB50Sensor,
    load_loop_mfb50 as load_loop_mfb50,
    loop_mfb50_sensor as loop_mfb50_sensor,
    loop_training_set as loop_training_set,
    save_loop_mfb50 as save_loop_mfb50,
)
from .measured import (
    filled_speed as filled_speed,
    record_arrays as record_arrays,
    speed_on_grid as speed_on_grid,
)
from .model_file import load_mfb50 as load_mfb50, save_mfb50 as save_mfb50
from .sensor import (
    INPUT_NAMES as INPUT_NAMES,
    SENSORS as SENSORS,
    SPEED_INPUT_NAMES as SPEED_INPUT_NAMES,
    MFB50Estimate as MFB50Estimate,
    MFB50Sensor as MFB50Sensor,
    lolimot_inputs as lolimot_inputs,
    moving_average_nan as moving_average_nan,
)
from .torque import (
    WINDOW_DEG as WINDOW_DEG,
    SyntheticTorque as SyntheticTorque,
    crank_speed as crank_speed,
    synthetic_torque as synthetic_torque,
)
