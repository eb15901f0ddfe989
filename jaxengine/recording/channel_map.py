"""Channel maps: which column of a file is which channel, its role, unit and linear scaling.

Written as `--columns time,wheel,pressure` (`parse_columns`) or as TOML (`load_channel_map`):

    [recording]            # all optional
    rate_hz = 100000.0     # sample rate when the file has no time column (or a check of it)
    time_unit = "s"        # unit of the time column: s, ms, us, ns or min
    sheet = "Run 1"        # Excel: the sheet to read
    angle_zero_deg = 0.0   # angle-domain files: the file angle of firing TDC (else found)
    speed_rpm = 1800.0     # angle-domain files: the engine speed (the file has no time)

    [channels.time]
    column = 0             # 0-based column index, or the column's name in the file
    [channels.wheel]
    column = 1
    role = "wheel"         # the name's role by default, when the name is a role
    unit = "V"
    [channels.pressure]
    column = "p_cyl1"
    role = "pressure"
    unit = "bar"
    gain = 20.0            # value = gain * (raw - offset)
    offset = 0.5           # in the raw unit

A channel named `time` (or with role "time") is the time axis. Columns not named are ignored.
A channel with role "angle" (deg) instead makes the file an angle-domain one: pressure per
crank-angle step, cycle after cycle (`jaxengine.recording.angle_import`); a pressure channel
whose column is "*" (`--columns angle,pressure*`) takes every later column, one cycle each.
"""

import dataclasses
import tomllib

from .errors import RecordingError
from .raw import ROLES


TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9, "min": 60.0}
"""Units a time column may be in, to seconds."""
SKIP = ("-", "skip", "_")
"""Names in `--columns` that skip a column."""
AXES = ("time", "angle")
"""Roles of an axis column: time (s) or crank angle (deg)."""


@dataclasses.dataclass(frozen=True)
class ChannelSpec:
    """One channel of a `ChannelMap`: where it is in the file, what it is and how to scale it.

    `column` is a 0-based index or the column's name in the file (None: the column whose name
    is `name`); `role` one of `ROLES` or "time" (None: told from the signal); `unit` the unit
    after scaling ("" keeps the file's); the value is `gain * (raw - offset)`, `offset` in the
    file's unit.

    !!! example
        ```python
        from jaxengine.recording import ChannelSpec
        ChannelSpec("pressure", column=2, role="pressure", unit="bar", gain=25.0, offset=0.1)
        ```
    """

    name: str
    column: int | str | None = None
    role: str | None = "other"
    unit: str = ""
    gain: float = 1.0
    offset: float = 0.0

    def __post_init__(self):
        if self.role is not None and self.role not in ROLES + AXES:
            raise ValueError(
                f"channel '{self.name}': role '{self.role}' is not one of {', '.join(ROLES + AXES)}"
            )
        if isinstance(self.column, int) and self.column < 0:
            raise ValueError(f"channel '{self.name}': column {self.column} must be >= 0")

    def scale(self, raw):
        """The channel's values from the file's `raw` values: `gain * (raw - offset)`."""
        if self.gain == 1.0 and self.offset == 0.0:
            return raw
        return self.gain * (raw - self.offset)


@dataclasses.dataclass(frozen=True)
class ChannelMap:
    """The user's description of a file's channels (see the module text for the TOML form).

    `positional` is True when the channels name the file's columns in order (`--columns`): then
    the file must have exactly as many columns.

    !!! example
        ```python
        from jaxengine.recording import ChannelMap, ChannelSpec
        cm = ChannelMap((ChannelSpec("time", 0, "time"), ChannelSpec("wheel", 1, "wheel")))
        cm.time.column, [c.name for c in cm.signals]      # 0, ['wheel']
        ```
    """

    channels: tuple[ChannelSpec, ...]
    rate_hz: float | None = None
    time_unit: str = "s"
    sheet: str | None = None
    positional: bool = False
    n_columns: int | None = None  # for `positional`: the column count named, skips included
    angle_zero_deg: float | None = None  # angle-domain: the file angle of firing TDC
    speed_rpm: float | None = None  # angle-domain: the engine speed (rpm)

    def __post_init__(self):
        names = [c.name for c in self.channels]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"channel map names {', '.join(twice)} more than once")
        if sum(c.role == "time" for c in self.channels) > 1:
            raise ValueError("channel map has more than one time channel")
        if sum(c.role == "angle" for c in self.channels) > 1:
            raise ValueError("channel map has more than one angle channel")
        if self.time_unit not in TIME_UNITS:
            raise ValueError(f"time_unit '{self.time_unit}' is not one of {', '.join(TIME_UNITS)}")

    @property
    def time(self) -> ChannelSpec | None:
        """The time channel, or None when the file has none (then `rate_hz` builds the time)."""
        return next((c for c in self.channels if c.role == "time"), None)

    @property
    def angle(self) -> ChannelSpec | None:
        """The crank-angle channel (deg) of an angle-domain file, or None."""
        return next((c for c in self.channels if c.role == "angle"), None)

    @property
    def signals(self) -> tuple[ChannelSpec, ...]:
        """The channels other than the time or angle axis, in map order."""
        return tuple(c for c in self.channels if c.role not in AXES)


def _role_of(name: str) -> str:
    return name if name in ROLES + AXES else "other"


def parse_columns(text: str | list[str] | tuple[str, ...]) -> ChannelMap:
    """A positional `ChannelMap` from `"time,wheel,pressure"` or `["time", "wheel", "pressure"]`.

    Each entry names the file's next column; `-` or `skip` skips one. A name that is a role (or
    `time`) has that role; `name:role` gives another name a role (`p1:pressure`); a role named
    more than once is numbered (`pressure,pressure` -> `pressure1`, `pressure2`). Other names are
    role "other". A last entry ending in `*` (`angle,pressure*`) takes that column and every later
    one (its column is then `"N*"`): an angle-domain file with one cycle per column.

    **Raises:** `ValueError` naming the entry that is not understood.

    !!! example
        ```python
        from jaxengine.recording import parse_columns
        cm = parse_columns("time,wheel,-,pressure,pressure")
        [(c.name, c.column, c.role) for c in cm.channels]
        # [('time', 0, 'time'), ('wheel', 1, 'wheel'), ('pressure1', 3, 'pressure'), ...]
        ```
    """
    items = text.split(",") if isinstance(text, str) else list(text)
    items = [str(i).strip() for i in items]
    if not items or all(not i for i in items):
        raise ValueError("--columns is empty; name the file's columns, e.g. time,wheel,pressure")
    parsed: list[tuple[int, str, str]] = []
    for col, item in enumerate(items):
        if not item:
            raise ValueError(f"--columns entry {col} is empty; use '-' to skip a column")
        if item.lower() in SKIP:
            continue
        if item.endswith("*") and col != len(items) - 1:
            raise ValueError(f"--columns entry '{item}': only the last entry may end in '*'")
        name, _, role = item.rstrip("*").partition(":")
        name, role = name.strip(), (role.strip() or _role_of(name.strip()))
        if role not in ROLES + AXES:
            raise ValueError(
                f"--columns entry '{item}': role '{role}' is not one of {', '.join(ROLES + AXES)}"
            )
        parsed.append((col, name, role))
    names = [n for _, n, _ in parsed]
    counter: dict[str, int] = {}
    specs = []
    for col, name, role in parsed:
        if names.count(name) > 1:
            if name not in ROLES:
                raise ValueError(f"--columns names '{name}' twice; give each column its own name")
            counter[name] = counter.get(name, 0) + 1
            name = f"{name}{counter[name]}"
        specs.append(ChannelSpec(name, f"{col}*" if items[col].endswith("*") else col, role))
    return ChannelMap(tuple(specs), positional=True, n_columns=len(items))


def load_channel_map(path: str) -> ChannelMap:
    """Read a TOML channel map (the module text shows its form).

    **Raises:** `RecordingError` naming the map file and the entry that is wrong.

    !!! example
        ```python
        import os, tempfile
        from jaxengine.recording import load_channel_map
        path = os.path.join(tempfile.mkdtemp(), "bench.toml")
        with open(path, "w") as f:
            f.write('[channels.time]\\ncolumn = 0\\n'
                    '[channels.p]\\ncolumn = 2\\nrole = "pressure"\\nunit = "bar"\\ngain = 20.0\\n')
        cm = load_channel_map(path)
        cm.signals[0].gain, cm.time.column        # 20.0, 0
        ```
    """
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise RecordingError(path, "no such channel map file") from None
    except tomllib.TOMLDecodeError as e:
        raise RecordingError(path, f"not valid TOML ({e})", fix="fix the syntax") from None
    top = doc.get("recording", {})
    unknown = set(doc) - {"recording", "channels"}
    if unknown:
        raise RecordingError(
            path,
            f"unknown table(s) {', '.join(sorted(unknown))}",
            fix="use [recording] and [channels.NAME]",
        )
    chans = doc.get("channels", {})
    if not isinstance(chans, dict) or not chans:
        raise RecordingError(
            path, "no [channels.NAME] tables", fix="add one per channel with its column"
        )
    keys = {"column", "role", "unit", "gain", "offset"}
    specs = []
    try:
        for name, entry in chans.items():
            if not isinstance(entry, dict):
                raise ValueError(f"[channels.{name}] must be a table")
            extra = set(entry) - keys
            if extra:
                raise ValueError(
                    f"[channels.{name}]: unknown key(s) {', '.join(sorted(extra))} "
                    f"(known: {', '.join(sorted(keys))})"
                )
            specs.append(
                ChannelSpec(
                    str(name),
                    column=entry.get("column"),
                    role=str(entry.get("role", _role_of(str(name)))),
                    unit=str(entry.get("unit", "")),
                    gain=float(entry.get("gain", 1.0)),
                    offset=float(entry.get("offset", 0.0)),
                )
            )
        rate, zero, rpm = (top.get(k) for k in ("rate_hz", "angle_zero_deg", "speed_rpm"))
        return ChannelMap(
            tuple(specs),
            rate_hz=None if rate is None else float(rate),
            time_unit=str(top.get("time_unit", "s")),
            sheet=top.get("sheet"),
            angle_zero_deg=None if zero is None else float(zero),
            speed_rpm=None if rpm is None else float(rpm),
        )
    except (ValueError, TypeError) as e:
        raise RecordingError(path, str(e), fix="fix the channel map") from None
