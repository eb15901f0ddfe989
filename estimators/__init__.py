"""Virtual sensors: sliding-mode observer, TDNN, LOLIMOT, synthetic torque."""

from ._heat_release_obs import heat_release as heat_release
from ._lolimot import Lolimot as Lolimot
from ._metrics import (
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
from ._mfb50 import (
    INPUT_NAMES as INPUT_NAMES,
    SENSORS as SENSORS,
    MFB50Estimate as MFB50Estimate,
    MFB50Sensor as MFB50Sensor,
    lolimot_inputs as lolimot_inputs,
    moving_average_nan as moving_average_nan,
)
from ._mfb50_data import (
    bench_mfb50 as bench_mfb50,
    dataset_arrays as dataset_arrays,
    measured_speed as measured_speed,
)
from ._mfb50_file import load_mfb50 as load_mfb50, save_mfb50 as save_mfb50
from ._misfire_baseline import (
    MisfireDetection as MisfireDetection,
    segment_time_misfire as segment_time_misfire,
)
from ._observe import (
    Observation as Observation,
    calibration_wiebe as calibration_wiebe,
    event_energy_fraction as event_energy_fraction,
    make_observer as make_observer,
    observe_batch as observe_batch,
    observe_intervals as observe_intervals,
)
from ._observer_gains import (
    ObserverGains as ObserverGains,
    check_gains as check_gains,
    design_gains as design_gains,
    scheduled_bandwidth as scheduled_bandwidth,
)
from ._observer_model import ObserverModel as ObserverModel, observer_model as observer_model
from ._observer_refine import refine_record as refine_record
from ._smo import (
    ObserverState as ObserverState,
    ObserverTrace as ObserverTrace,
    SlidingModeObserver as SlidingModeObserver,
    ToothInterval as ToothInterval,
    open_loop_cycle as open_loop_cycle,
)
from ._synthetic_torque import (
    WINDOW_DEG as WINDOW_DEG,
    SyntheticTorque as SyntheticTorque,
    crank_speed as crank_speed,
    synthetic_torque as synthetic_torque,
)
from ._tdnn import TDNN as TDNN, Normaliser as Normaliser, TDNNState as TDNNState
from ._tdnn_crank import (
    crank_record as crank_record,
    pressure_per_degree as pressure_per_degree,
    speed_per_degree as speed_per_degree,
)
from ._tdnn_file import check_rate as check_rate, load_tdnn as load_tdnn, save_tdnn as save_tdnn
from ._tdnn_input import (
    aligned_record as aligned_record,
    cycle_average as cycle_average,
    decimate as decimate,
    pressure_signal as pressure_signal,
    records_from_dataset as records_from_dataset,
    records_from_result as records_from_result,
    speed_signal as speed_signal,
)
from ._tooth_periods import speed_noise as speed_noise, tooth_intervals as tooth_intervals
