"""Indicating analysis from cylinder pressure: pegging, TDC, IMEP, heat release, MFB.

Every function takes arrays [..., n_samples] of pressure (Pa) with their crank angles
(deg after firing TDC, [n_samples]) and volumes (m^3), is jit-able and batches over the
leading axes. Bad input raises a ValueError naming the problem before anything compiles.
"""

from ._imep import imep as imep, imep_parts as imep_parts, ImepParts as ImepParts
from ._pegging import (
    peg_intake as peg_intake,
    peg_polytropic as peg_polytropic,
    pegging_offset as pegging_offset,
)
from ._rassweiler_whitrow import (
    rassweiler_whitrow as rassweiler_whitrow,
    RassweilerWhitrow as RassweilerWhitrow,
)
from ._synthetic import (
    gamma_of_temperature as gamma_of_temperature,
    synthetic_cycle as synthetic_cycle,
    wiebe_mfb as wiebe_mfb,
    wiebe_mfb_at as wiebe_mfb_at,
)
from ._features import (
    cov_imep as cov_imep,
    max_pressure_rise_rate as max_pressure_rise_rate,
    peak_pressure as peak_pressure,
)
from ._tdc import tdc_estimate as tdc_estimate, tdc_offset as tdc_offset, TdcEstimate as TdcEstimate
from ._heat_release import (
    heat_release as heat_release,
    HeatRelease as HeatRelease,
    HeatReleaseMfb as HeatReleaseMfb,
    mfb_from_heat_release as mfb_from_heat_release,
)
from ._wiebe_fit import wiebe_from_mfb as wiebe_from_mfb, WiebeFit as WiebeFit
from ._averaging import casma as casma, moving_average as moving_average
from ._knock import knock as knock, Knock as Knock
from ._pipeline import cycle_features as cycle_features, CycleFeatures as CycleFeatures
from ._readers import read_hdf5 as read_hdf5, read_text_trace as read_text_trace
from ._report import analyze_record as analyze_record
