"""Bench recordings in: text, Excel, MDF4, MATLAB, TDMS and HDF5 files as `RawRecording`s.

Channels are named by the user (`--columns time,wheel,pressure`, or a TOML channel map with units
and gains), or else classified from their signals with the guess said in `notes`.

!!! example
    ```python
    import os, tempfile
    import numpy as np
    from jaxengine.recording import read_recording
    path = os.path.join(tempfile.mkdtemp(), "run.txt")
    t = np.arange(20_000) / 1e4
    np.savetxt(path, np.c_[t, 1 + np.sin(60 * t)], delimiter="\\t")
    rec = read_recording(path, columns="time,pressure")
    rec.rate_hz, rec.channels["pressure"].shape        # 10000.0, (20000,)
    ```
"""

from .angle_axis import (
    AngleRecording as AngleRecording,
    is_angle_domain as is_angle_domain,
    looks_like_angle_axis as looks_like_angle_axis,
    read_angle_recording as read_angle_recording,
)
from .angle_batch import (
    angle_summary_line as angle_summary_line,
    import_angle_recordings as import_angle_recordings,
)
from .angle_import import (
    AngleOptions as AngleOptions,
    calibrate_angle_recording as calibrate_angle_recording,
)
from .assemble import (
    MIN_SAMPLES as MIN_SAMPLES,
    RATE_TOLERANCE as RATE_TOLERANCE,
    assemble as assemble,
)
from .batch import ImportErrorLine as ImportErrorLine, import_recordings as import_recordings
from .blas_threads import blas_threads as blas_threads
from .channel_map import (
    SKIP as SKIP,
    TIME_UNITS as TIME_UNITS,
    ChannelMap as ChannelMap,
    ChannelSpec as ChannelSpec,
    load_channel_map as load_channel_map,
    parse_columns as parse_columns,
)
from .checks import (
    FLAT_RATIO as FLAT_RATIO,
    SATURATED_FRACTION as SATURATED_FRACTION,
    ChannelStats as ChannelStats,
    channel_problem as channel_problem,
    check_channel as check_channel,
    noise_level as noise_level,
)
from .classify import classify_channels as classify_channels, schmitt as schmitt
from .compression import inner_suffix as inner_suffix, read_bytes as read_bytes
from .dataset import records_dataset as records_dataset
from .engine import engine_for_recording as engine_for_recording
from .errors import RecordingError as RecordingError
from .excel import read_excel as read_excel
from .hdf5 import is_dataset_file as is_dataset_file, read_hdf5 as read_hdf5
from .mat import read_mat as read_mat
from .mdf import read_mdf as read_mdf
from .pipeline import (
    ConditionedRecording as ConditionedRecording,
    ImportedRecording as ImportedRecording,
    ImportOptions as ImportOptions,
    calibrate_recording as calibrate_recording,
    condition_recording as condition_recording,
    import_recording as import_recording,
)
from .raw import ROLES as ROLES, RawRecording as RawRecording
from .read import SUFFIXES as SUFFIXES, read_recording as read_recording, read_table as read_table
from .synthetic import synthetic_recording as synthetic_recording
from .synthetic_angle import write_angle_recording as write_angle_recording
from .table import (
    Column as Column,
    Table as Table,
    on_fastest_raster as on_fastest_raster,
    split_unit as split_unit,
)
from .tdc_calibration import (
    CalibratedCycles as CalibratedCycles,
    calibrate_tdc_and_transducer as calibrate_tdc_and_transducer,
    compression_peak_deg as compression_peak_deg,
    looks_motored as looks_motored,
)
from .tdms import read_tdms as read_tdms
from .text import read_text as read_text
from .wheel_checks import check_decoding as check_decoding
