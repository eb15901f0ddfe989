"""Indicating analysis from cylinder pressure: pegging, TDC, IMEP, heat release, MFB.

Every function takes arrays [..., n_samples] of pressure (Pa) with their crank angles
(deg after firing TDC, [n_samples]) and volumes (m^3), is jit-able and batches over the
leading axes. Bad input raises a ValueError naming the problem before anything compiles.
"""

from ._averaging import casma as casma, moving_average as moving_average
from ._features import (
    cov_imep as cov_imep,
    max_pressure_rise_rate as max_pressure_rise_rate,
    peak_pressure as peak_pressure,
)
from ._heat_release import (
    HeatRelease as HeatRelease,
    HeatReleaseMfb as HeatReleaseMfb,
    heat_release as heat_release,
    mfb_from_heat_release as mfb_from_heat_release,
)
from ._imep import ImepParts as ImepParts, imep as imep, imep_parts as imep_parts
from ._knock import Knock as Knock, knock as knock
from ._pegging import (
    peg_intake as peg_intake,
    peg_polytropic as peg_polytropic,
    pegging_offset as pegging_offset,
)
from ._pipeline import CycleFeatures as CycleFeatures, cycle_features as cycle_features
from ._plausibility import (
    PressureLevelError as PressureLevelError,
    check_pressure_levels as check_pressure_levels,
)
from ._rassweiler_whitrow import (
    RassweilerWhitrow as RassweilerWhitrow,
    rassweiler_whitrow as rassweiler_whitrow,
)
from ._readers import (
    pressure_scale as pressure_scale,
    read_hdf5 as read_hdf5,
    read_text_trace as read_text_trace,
    to_cycle_axis as to_cycle_axis,
)
from ._report import analyze_record as analyze_record
from ._synthetic import (
    gamma_of_temperature as gamma_of_temperature,
    synthetic_cycle as synthetic_cycle,
    wiebe_mfb as wiebe_mfb,
    wiebe_mfb_at as wiebe_mfb_at,
)
from ._tdc import (
    TDC_REASONS as TDC_REASONS,
    TdcEstimate as TdcEstimate,
    tdc_estimate as tdc_estimate,
    tdc_offset as tdc_offset,
)
from ._transducer_calibration import (
    CALIBRATION_REASONS as CALIBRATION_REASONS,
    REFERENCE_LEVELS_PA as REFERENCE_LEVELS_PA,
    TransducerCalibration as TransducerCalibration,
    calibrate_transducer as calibrate_transducer,
)
from ._wiebe_fit import MfbWiebeFit as MfbWiebeFit, wiebe_from_mfb as wiebe_from_mfb
