"""Virtual sensors: sliding-mode observer, TDNN, LOLIMOT, synthetic torque."""

from jaxengine.reduced import (
    ObserverModel as ObserverModel,
    observer_model as observer_model,
)

from .baselines import (
    baseline_scores as baseline_scores,
    map_mean_cycle as map_mean_cycle,
    mean_cycle as mean_cycle,
)
from .cycle_scores import (
    CycleScores as CycleScores,
    cycle_skill as cycle_skill,
    score_cycles as score_cycles,
)
from .metrics import (
    cumulative_power as cumulative_power,
    cycle_peaks as cycle_peaks,
    cycle_windows as cycle_windows,
    cycles_on_angle_grid as cycles_on_angle_grid,
    dpdt_near_peak as dpdt_near_peak,
    harmonics_holding as harmonics_holding,
    mfb50_error as mfb50_error,
    msc as msc,
    peak_errors as peak_errors,
    r2 as r2,
)
from .mfb50 import (
    INPUT_NAMES as INPUT_NAMES,
    SENSORS as SENSORS,
    WINDOW_DEG as WINDOW_DEG,
    Lolimot as Lolimot,
    LoopMFB50Sensor as LoopMFB50Sensor,
    MFB50Estimate as MFB50Estimate,
    MFB50Sensor as MFB50Sensor,
    SyntheticTorque as SyntheticTorque,
    bench_mfb50 as bench_mfb50,
    crank_speed as crank_speed,
    dataset_arrays as dataset_arrays,
    load_loop_mfb50 as load_loop_mfb50,
    load_mfb50 as load_mfb50,
    lolimot_inputs as lolimot_inputs,
    loop_mfb50_sensor as loop_mfb50_sensor,
    loop_training_set as loop_training_set,
    measured_speed as measured_speed,
    moving_average_nan as moving_average_nan,
    save_loop_mfb50 as save_loop_mfb50,
    save_mfb50 as save_mfb50,
    synthetic_torque as synthetic_torque,
)
from .misfire import (
    MisfireDetection as MisfireDetection,
    segment_time_misfire as segment_time_misfire,
)
from .observer import (
    Observation as Observation,
    ObserverGains as ObserverGains,
    ObserverState as ObserverState,
    ObserverTrace as ObserverTrace,
    SlidingModeObserver as SlidingModeObserver,
    ToothInterval as ToothInterval,
    calibration_wiebe as calibration_wiebe,
    check_gains as check_gains,
    design_gains as design_gains,
    event_energy_fraction as event_energy_fraction,
    make_observer as make_observer,
    observe_batch as observe_batch,
    observe_intervals as observe_intervals,
    observed_heat_release as observed_heat_release,
    open_loop_cycle as open_loop_cycle,
    refine_record as refine_record,
    scheduled_bandwidth as scheduled_bandwidth,
    speed_noise as speed_noise,
    tooth_intervals as tooth_intervals,
)
from .tdnn import (
    TDNN as TDNN,
    Normaliser as Normaliser,
    TDNNConfig as TDNNConfig,
    TDNNState as TDNNState,
    aligned_record as aligned_record,
    check_rate as check_rate,
    crank_record as crank_record,
    cycle_average as cycle_average,
    decimate as decimate,
    load_tdnn as load_tdnn,
    pressure_per_degree as pressure_per_degree,
    pressure_signal as pressure_signal,
    records_from_dataset as records_from_dataset,
    records_from_result as records_from_result,
    save_tdnn as save_tdnn,
    speed_per_degree as speed_per_degree,
    speed_signal as speed_signal,
    tdnn_config as tdnn_config,
)
