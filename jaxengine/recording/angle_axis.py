"""Angle-domain recordings: pressure per crank-angle step, cycle after cycle (AVL IndiCom, Kistler
KiBox and most indicating systems export this), read into cycles on the file's angle axis.

Two layouts: one pressure column with the angle repeating (it wraps back at each new cycle, or
runs on and is split every 720 deg), or one column per cycle beside one angle column
(`--columns angle,pressure*`). A file may hold only part of a cycle (an IVC..EVO window). The
angle is the file's: its zero need not be firing TDC (`jaxengine.recording.angle_import` finds
TDC). Without a channel map, a first column that is a repeating ramp is taken as the angle
(`looks_like_angle_axis`), the guess said in `notes`.
"""

import dataclasses
import os

import numpy as np

from .channel_map import ChannelMap, ChannelSpec, load_channel_map, parse_columns
from .compression import inner_suffix
from .errors import RecordingError
from .read import read_table
from .table import Column, Table
from .text import read_text


MIN_SPAN_DEG = 180.0
"""The shortest angle window (deg) a file's cycle may cover: the closed part (IVC..EVO)."""
STEP_TOLERANCE = 0.01
"""Relative spread of the angle step (to the file's step) that is still one uniform axis."""
_ANGLE_WORDS = ("angle", "deg", "crank", "kw", "°", "ca")
_TIME_WORDS = ("time", "zeit", "sec", "[s]", "(s)")


@dataclasses.dataclass(frozen=True)
class AngleRecording:
    """An angle-domain file read into cycles (what `read_angle_recording` returns).

    **Fields:** `path`; `angle_deg` [n] the file's angles of each cycle's samples (deg,
    ascending, uniform `step_deg`); `values` [n_cycles, n] the pressure channel after the map's
    gain and offset, in `unit` ("bar", "Pa", "kPa", "MPa", "psi" or "V"); `pressure` the
    channel's name; `full` whether a cycle covers 720 deg (else a window, e.g. IVC..EVO);
    `first_rows` [n_cycles] each cycle's first file line; `speed_rpm` (rpm, NaN when neither the
    file nor the user gives it); `angle_zero_deg` the file angle of firing TDC when the user gave
    it (else None: found from the pressure); `guessed` (the angle axis or unit was told from the
    data); `notes`.
    """

    path: str
    angle_deg: np.ndarray
    values: np.ndarray
    unit: str
    pressure: str
    step_deg: float
    full: bool
    first_rows: np.ndarray
    speed_rpm: float
    angle_zero_deg: float | None
    guessed: bool
    notes: tuple[str, ...]

    @property
    def n_cycles(self) -> int:
        """Number of cycles."""
        return int(self.values.shape[0])


def _words(name: str | None, words) -> bool:
    low = (name or "").lower()
    return any(w in low for w in words)


def looks_like_angle_axis(values, name: str | None = None) -> bool:
    """Whether a column is a crank-angle axis: a ramp of one uniform step (0.01..10 deg) that
    either repeats (wraps back once per cycle) or spans one cycle or its closed part (180 to 720
    deg), within -1080..1440 deg. A name saying time rules it out; one saying angle is taken.

    !!! example
        ```python
        import numpy as np
        from jaxengine.recording.angle_axis import looks_like_angle_axis
        looks_like_angle_axis(np.tile(np.arange(-360.0, 360.0, 0.5), 3))     # True
        looks_like_angle_axis(np.arange(20_000) / 1e4)                        # False: 2 s of time
        ```
    """
    a = np.asarray(values, np.float64)
    if a.size < 20 or not np.all(np.isfinite(a)) or _words(name, _TIME_WORDS):
        return False
    d = np.diff(a)
    up = d[d > 0]
    if up.size < 0.9 * d.size:
        return False
    step = float(np.median(up))
    uniform = np.mean(np.abs(up - step) <= STEP_TOLERANCE * step) > 0.99
    if _words(name, _ANGLE_WORDS) and uniform:
        return True
    if not (uniform and 0.01 <= step <= 10.0 and -1080.0 <= a.min() and a.max() <= 1440.0):
        return False
    cuts = np.flatnonzero(d < 0) + 1
    spans = [float(np.ptp(s)) + step for s in np.split(a, cuts) if s.size > 1]
    whole = spans[1:-1] if len(spans) > 2 else spans
    return bool(whole) and all(MIN_SPAN_DEG <= s <= 720.0 + 1.5 * step for s in whole)


def _cmap(path, columns, channel_map) -> ChannelMap | None:
    if columns is not None and channel_map is not None:
        raise RecordingError(path, "both columns and a channel map given", fix="give one of them")
    try:
        if columns is not None:
            return parse_columns(columns)
        if isinstance(channel_map, str | os.PathLike):
            return load_channel_map(os.fspath(channel_map))
    except ValueError as e:
        if isinstance(e, RecordingError):
            raise
        raise RecordingError(path, str(e)) from None
    return channel_map


def _table(path: str, sheet) -> Table:
    if os.path.isfile(path) and inner_suffix(path) == "" and os.path.getsize(path) > 0:
        return read_text(path)  # exports without a suffix (pExpA25): text
    return read_table(path, sheet=sheet)


def _column(path, table: Table, spec: ChannelSpec) -> list[Column]:
    col = spec.name if spec.column is None else spec.column
    if isinstance(col, str) and col.endswith("*") and col[:-1].isdigit():
        found = table.columns[int(col[:-1]) :]
    elif isinstance(col, int):
        found = table.columns[col : col + 1]
    else:
        found = [c for c in table.columns if col in (c.name, c.key)]
    if not found:
        raise RecordingError(
            path,
            f"no column {col!r} for channel '{spec.name}' (the file has {len(table.columns)})",
            fix="check --columns or the channel map",
        )
    return list(found)


def _channels(path, table: Table, cmap: ChannelMap | None):
    """(angle column, pressure columns, pressure spec or None, notes, guessed)."""
    if cmap is None:
        first = table.columns[0]
        if not looks_like_angle_axis(first.values, first.name):
            raise RecordingError(
                path,
                "the first column is not a crank-angle axis (a ramp of one step)",
                fix="name the columns, e.g. --columns angle,pressure",
            )
        rest = table.columns[1:]
        if not rest:
            raise RecordingError(path, "no pressure column beside the angle", fix="check the file")
        layout = "one cycle per column" if len(rest) > 1 else "the pressure"
        note = f"column 0 taken as the crank angle (a repeating ramp), the others as {layout}"
        return first, rest, None, [note + " (name them with --columns angle,pressure*)"], True
    if cmap.angle is None:
        raise RecordingError(
            path, "the channel map has no angle channel", fix="name it, e.g. --columns angle,..."
        )
    (angle,) = _column(path, table, cmap.angle)[:1]
    specs = [c for c in cmap.signals if c.role == "pressure"]
    if len(specs) != 1:
        raise RecordingError(
            path,
            f"{len(specs)} pressure channels in the map: an angle-domain file needs one",
            fix="name one, e.g. --columns angle,pressure (or angle,pressure* for one per column)",
        )
    wide = isinstance(specs[0].column, str) and specs[0].column.endswith("*")
    if cmap.positional and not wide and cmap.n_columns != len(table.columns):
        raise RecordingError(
            path,
            f"--columns names {cmap.n_columns} columns but the file has {len(table.columns)}",
            fix="name every column ('-' skips one), or end with pressure* for one per column",
        )
    return angle, _column(path, table, specs[0]), specs[0], [], False


def _bad(path, problem, row, fix):
    return RecordingError(path, problem, channel="angle", row=row, fix=fix)


def _split(path, a: np.ndarray, table: Table):
    """(cycle start rows, their length, step, notes): the angle split into cycles."""
    line = table.line_of
    if not np.all(np.isfinite(a)):
        r = int(np.flatnonzero(~np.isfinite(a))[0])
        raise _bad(path, "not a number", line(r), "fill or cut the row")
    d = np.diff(a)
    up = d[d > 0]
    if up.size == 0:
        raise _bad(path, "does not increase", line(0), "check the angle column")
    step = float(np.round(np.median(up), 9))
    # a wrap: back by more than half a cycle's span so far; a smaller step back is an error
    starts = [0]
    for i in np.flatnonzero(d <= 0):
        if a[i + 1] <= a[starts[-1]] + 0.5 * (a[i] - a[starts[-1]]) and a[i] - a[starts[-1]] > 90:
            starts.append(int(i) + 1)
            continue
        raise _bad(
            path,
            f"does not increase within a cycle ({a[i]:g} then {a[i + 1]:g} deg)",
            line(int(i) + 1),
            "check the angle column: a new cycle starts with a drop of at least half a cycle",
        )
    bounds = starts + [a.size]
    for s, e in zip(bounds[:-1], bounds[1:], strict=True):
        dd = d[s : e - 1]
        off = np.flatnonzero(np.abs(dd - step) > STEP_TOLERANCE * step)
        if off.size:
            r = s + int(off[0]) + 1
            raise _bad(
                path,
                f"the angle step varies ({dd[off[0]]:g} deg where the file's step is {step:g})",
                line(r),
                "export on a uniform crank-angle grid",
            )
    notes = []
    if len(starts) == 1 and np.ptp(a) + step > 720.0 + 0.5 * step:
        # runs on: one cycle every 720 deg from the first sample
        per = int(round(720.0 / step))
        starts = list(range(0, a.size - per + 1, per))
        if a.size % per:
            notes.append(f"the last {a.size % per} rows (less than a cycle) left out")
        return np.asarray(starts), per, step, notes
    lengths = np.diff(bounds)
    n = int(np.max(lengths))
    keep = [s for s, m in zip(starts, lengths, strict=True) if m == n]
    for s, m in zip(starts, lengths, strict=True):
        if m != n and s not in (starts[0], starts[-1]):
            raise _bad(path, f"a cycle of {m} rows among cycles of {n}", line(s), "check the file")
    if len(keep) < len(starts):
        notes.append(f"{len(starts) - len(keep)} incomplete cycle(s) at the ends left out")
    return np.asarray(keep), n, step, notes


_UNITS = ("bar", "pa", "kpa", "mpa", "psi", "v", "mbar")


def _unit(path, spec: ChannelSpec | None, col: Column, values) -> tuple[str, list[str]]:
    unit = (spec.unit if spec is not None and spec.unit else col.unit or "").strip()
    if unit:
        if unit.lower() not in _UNITS:
            raise RecordingError(
                path,
                f"unit '{unit}' is not a pressure unit",
                channel=spec.name if spec else "pressure",
                fix="give one of bar, Pa, kPa, MPa, psi or V in the channel map",
            )
        return {"pa": "Pa", "kpa": "kPa", "mpa": "MPa", "v": "V"}.get(unit.lower(), unit), []
    peak = float(np.nanmax(values))
    for guess, lo, hi in (("Pa", 3e5, 4e7), ("kPa", 300.0, 4e4), ("bar", 3.0, 400.0)):
        if lo <= peak < hi:
            return guess, [f"pressure unit taken as {guess} (peak {peak:.4g}): give it in the map"]
    raise RecordingError(
        path,
        f"the pressure's unit is not given and its peak {peak:.3g} fits none",
        channel="pressure",
        fix="give the unit in the channel map ([channels.pressure] unit = ...)",
    )


def read_angle_recording(
    path: str | os.PathLike,
    *,
    columns: str | list[str] | None = None,
    channel_map: ChannelMap | str | None = None,
    speed_rpm: float | None = None,
    angle_zero_deg: float | None = None,
    sheet: str | None = None,
) -> AngleRecording:
    """Read an angle-domain file into cycles (module text: the layouts).

    `columns` (`"angle,pressure"`, `"angle,pressure*"`) or `channel_map` (a `ChannelMap` or its
    TOML, with unit, gain and offset) name the channels; with neither the first column must be an
    angle axis (`looks_like_angle_axis`) and the others are the pressure. `speed_rpm` (rpm) and
    `angle_zero_deg` (the file angle of firing TDC) override the map's `[recording]` values.

    **Raises:** `RecordingError` naming the file and line: an angle that does not increase
    within a cycle, a varying step, fewer than one cycle (a window under `MIN_SPAN_DEG`), cycles
    of different lengths.

    !!! example
        ```python
        import os, tempfile
        import numpy as np
        from jaxengine.recording import read_angle_recording
        path = os.path.join(tempfile.mkdtemp(), "indicom.txt")
        a = np.arange(-360.0, 360.0, 1.0)
        p = 1.0 + 30.0 * np.exp(-(a / 40.0) ** 2)                      # bar
        np.savetxt(path, np.c_[np.tile(a, 3), np.tile(p, 3)], delimiter="\\t")
        rec = read_angle_recording(path, columns="angle,pressure", speed_rpm=1500.0)
        rec.values.shape, rec.full, rec.unit                            # (3, 720), True, 'bar'
        ```
    """
    path = os.fspath(path)
    cmap = _cmap(path, columns, channel_map)
    table = _table(path, sheet if sheet is not None else (cmap.sheet if cmap else None))
    angle_col, p_cols, spec, notes, guessed = _channels(path, table, cmap)
    a = np.asarray(angle_col.values, np.float64)
    starts, n, step, more = _split(path, a, table)
    notes += more
    if len(p_cols) > 1:  # one cycle per column: the angle axis is one cycle
        if len(starts) != 1:
            raise _bad(
                path, "wraps in a file with one cycle per column", table.line_of(int(starts[1])), ""
            )
        values = np.stack(
            [np.asarray(c.values, np.float64)[starts[0] : starts[0] + n] for c in p_cols]
        )
    else:
        x = np.asarray(p_cols[0].values, np.float64)
        values = np.stack([x[s : s + n] for s in starts])
    axis = a[starts[0] : starts[0] + n].copy()
    if np.ptp(axis) + step < MIN_SPAN_DEG:
        raise _bad(
            path,
            f"fewer than one cycle: the angle spans {np.ptp(axis):g} deg (rows "
            f"{table.line_of(int(starts[0]))}..{table.line_of(int(starts[0]) + n - 1)})",
            table.line_of(int(starts[0])),
            f"give whole cycles or their closed part (>= {MIN_SPAN_DEG:g} deg)",
        )
    rel = a[np.add.outer(starts, np.arange(n))] - axis
    shift = rel - 720.0 * np.round(rel / 720.0)
    if np.any(np.abs(shift) > STEP_TOLERANCE * step):
        k = int(np.argmax(np.any(np.abs(shift) > STEP_TOLERANCE * step, axis=1)))
        raise _bad(
            path,
            "this cycle's angles differ from the first cycle's",
            table.line_of(int(starts[k])),
            "",
        )
    if abs(np.ptp(axis) - 720.0) < 0.5 * step:  # 0..720 inclusive: the last repeats the first
        axis, values = axis[:-1], values[:, :-1]
    full = bool(np.ptp(axis) + step >= 720.0 - 0.5 * step)
    if spec is not None:
        values = spec.scale(values)
    unit, unit_notes = _unit(path, spec, p_cols[0], values)
    rpm = speed_rpm if speed_rpm is not None else (cmap.speed_rpm if cmap else None)
    zero = angle_zero_deg if angle_zero_deg is not None else (cmap.angle_zero_deg if cmap else None)
    if rpm is None:
        notes.append("speed unknown (the file has no time): give --speed-rpm")
    return AngleRecording(
        path=path,
        angle_deg=axis,
        values=values,
        unit=unit,
        pressure=spec.name if spec is not None else "pressure",
        step_deg=step,
        full=full,
        first_rows=np.asarray([table.line_of(int(s)) or int(s) for s in starts]),
        speed_rpm=float("nan") if rpm is None else float(rpm),
        angle_zero_deg=None if zero is None else float(zero),
        guessed=guessed or bool(unit_notes),
        notes=tuple(table.notes) + tuple(notes) + tuple(unit_notes),
    )


def is_angle_domain(
    path: str | os.PathLike,
    *,
    columns: str | list[str] | None = None,
    channel_map: ChannelMap | str | os.PathLike | None = None,
) -> bool:
    """Whether `path` is to be read as an angle-domain file: the channels name an angle, or,
    with none named, its first column is an angle axis (`looks_like_angle_axis`).

    !!! example
        ```python
        from jaxengine.recording.angle_axis import is_angle_domain
        is_angle_domain("run.txt", columns="angle,pressure")      # True
        ```
    """
    path = os.fspath(path)
    cmap = _cmap(path, columns, channel_map)
    if cmap is not None:
        return cmap.angle is not None
    try:
        table = _table(path, None)
    except RecordingError:
        return False
    if not table.columns or table.time_s is not None:
        return False
    return looks_like_angle_axis(table.columns[0].values, table.columns[0].name)
