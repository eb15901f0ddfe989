"""`read_recording`: any bench file by its suffix, mapped, checked and classified."""

import os

from .assemble import assemble
from .channel_map import ChannelMap, load_channel_map, parse_columns
from .compression import inner_suffix
from .errors import RecordingError
from .excel import EXCEL_SUFFIXES, read_excel
from .hdf5 import HDF5_SUFFIXES, read_hdf5
from .mat import MAT_SUFFIXES, read_mat
from .mdf import MDF_SUFFIXES, read_mdf
from .raw import RawRecording
from .table import Table
from .tdms import TDMS_SUFFIXES, read_tdms
from .text import TEXT_SUFFIXES, read_text


SUFFIXES = (
    TEXT_SUFFIXES + EXCEL_SUFFIXES + MDF_SUFFIXES + MAT_SUFFIXES + TDMS_SUFFIXES + HDF5_SUFFIXES
)
"""Every suffix `read_recording` reads (text also below .gz, .bz2 or .xz)."""


def read_table(path: str, *, sheet: str | None = None) -> Table:
    """The columns of a bench file, by the reader its suffix names (`SUFFIXES`).

    **Raises:** `RecordingError` for a missing, empty or unreadable file or an unknown suffix.

    !!! example
        ```python
        import os, tempfile
        from jaxengine.recording import read_table
        path = os.path.join(tempfile.mkdtemp(), "run.tsv")
        with open(path, "w") as f:
            f.write("0\\t1.5\\n1e-5\\t1.6\\n")
        [c.values.tolist() for c in read_table(path).columns]   # [[0.0, 1e-05], [1.5, 1.6]]
        ```
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise RecordingError(path, "no such file", fix="check the path")
    if os.path.isdir(path):
        raise RecordingError(path, "is a folder, not a recording", fix="give the files in it")
    if os.path.getsize(path) == 0:
        raise RecordingError(path, "is empty", fix="record again or pick another file")
    ext = inner_suffix(path)
    if ext in TEXT_SUFFIXES:
        return read_text(path)
    if ext in EXCEL_SUFFIXES:
        return read_excel(path, sheet=sheet)
    if ext in MDF_SUFFIXES:
        return read_mdf(path)
    if ext in MAT_SUFFIXES:
        return read_mat(path)
    if ext in TDMS_SUFFIXES:
        return read_tdms(path)
    if ext in HDF5_SUFFIXES:
        return read_hdf5(path)
    if ext == ".xls":
        raise RecordingError(path, "an old .xls workbook", fix="save it as .xlsx or .csv")
    raise RecordingError(
        path,
        f"unknown suffix '{ext}'",
        fix=f"rename it to one of {', '.join(SUFFIXES)} if it is one of those formats",
    )


def read_recording(
    path: str,
    *,
    columns: str | list[str] | None = None,
    channel_map: ChannelMap | str | None = None,
    rate_hz: float | None = None,
    sheet: str | None = None,
    check: bool = True,
) -> RawRecording:
    """Read a bench recording: text (.txt .csv .tsv .dat .asc, also .gz .bz2 .xz), Excel,
    MDF4, MATLAB, TDMS or HDF5.

    `columns` names the file's columns in order (`"time,wheel,pressure"`, `-` skips one; see
    `parse_columns`); `channel_map` gives column, role, unit, gain and offset per channel (a
    `ChannelMap` or the path of its TOML); with neither, a time column is found by its name or
    its uniform step and the other channels are classified from their signals
    (`classify_channels`; `guessed` is then True and `notes` say why). `rate_hz` (Hz) builds the
    time when the file has none, or is checked against its time column (0.5 %). `sheet` picks an
    Excel sheet. `check` raises for a flat, saturated or dead channel (else they are noted).

    **Raises:** `RecordingError`, one line naming the file, the line or channel and the fix.

    !!! example
        ```python
        import os, tempfile
        import numpy as np
        from jaxengine.recording import read_recording
        path = os.path.join(tempfile.mkdtemp(), "run.csv")
        t = np.arange(2000) / 1e4
        np.savetxt(path, np.c_[t, np.sin(60 * t)], delimiter=",", header="t [s],p [bar]")
        rec = read_recording(path, columns="time,pressure", rate_hz=1e4)
        rec.units, rec.guessed      # {'pressure': 'bar'}, False
        ```
    """
    path = os.fspath(path)
    if columns is not None and channel_map is not None:
        raise RecordingError(path, "both columns and a channel map given", fix="give one of them")
    cmap = None
    try:
        if columns is not None:
            cmap = parse_columns(columns)
        elif isinstance(channel_map, str | os.PathLike):
            cmap = load_channel_map(os.fspath(channel_map))
        else:
            cmap = channel_map
    except ValueError as e:
        if isinstance(e, RecordingError):
            raise
        raise RecordingError(path, str(e)) from None
    if cmap is not None and cmap.angle is not None:
        raise RecordingError(
            path,
            f"channel '{cmap.angle.name}' is a crank angle: an angle-domain file",
            fix="read it with jaxengine.recording.read_angle_recording",
        )
    table = read_table(path, sheet=sheet if sheet is not None else (cmap.sheet if cmap else None))
    return assemble(table, cmap, rate_hz=rate_hz, check=check)
