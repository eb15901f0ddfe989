"""Trigger-wheel patterns: which of N equally spaced tooth positions carry a tooth."""

import re

import equinox as eqx
import numpy as np


# Known multi-gap layouts, as runs of (teeth, missing positions after them). Tooth 0 is the first
# tooth of the first run, i.e. the tooth after the last gap listed. Layouts from the Speeduino
# decoders: Subaru H4 "13-missing-16-missing-1-missing", H6 "19-m-10-m-1-m", Mitsubishi 4B11
# 36-2-1 (17 teeth, 1 missing, 16 teeth, 2 missing).
_KNOWN_RUNS = {
    "36-2-2-2": ((13, 2), (16, 2), (1, 2)),
    "36-2-2-2-h4": ((13, 2), (16, 2), (1, 2)),
    "36-2-2-2-h6": ((19, 2), (10, 2), (1, 2)),
    "36-2-1": ((17, 1), (16, 2)),
}

_GRAMMAR = (
    '"N-M" (N equally spaced positions, M consecutive missing: "60-2", "36-1", "24-1", "4-1"), '
    '"N" or "N-0" (no gap, e.g. an encoder disc "360"), a known multi-gap layout '
    f"({', '.join(sorted(_KNOWN_RUNS))}), or runs of teeth and missing positions "
    '"runs:13-2,16-2,1-2"'
)


class WheelPattern(eqx.Module):
    """Which of `n_positions` equally spaced positions carry a tooth (all fields static).

    Positions are numbered from tooth 0, the first tooth after the reference gap; `missing` lists
    the empty positions. Build one with [`jaxengine.sensors.wheel_pattern`][] from a string.

    !!! example
        ```python
        import jaxengine as je
        p = je.sensors.wheel_pattern("60-2")
        p.n_teeth, p.pitch_deg, p.gap_before[:2]      # 58, 6.0, [2, 0]
        ```
    """

    n_positions: int = eqx.field(static=True)
    missing: tuple[int, ...] = eqx.field(static=True)
    name: str = eqx.field(static=True, default="")

    def __check_init__(self):
        if self.n_positions < 1:
            raise ValueError(f"WheelPattern.n_positions must be >= 1, got {self.n_positions}.")
        if 0 in self.missing:
            raise ValueError(
                "WheelPattern.missing must not contain position 0: tooth 0 is a tooth."
            )
        if any(not 0 <= m < self.n_positions for m in self.missing):
            raise ValueError(
                f"WheelPattern.missing holds positions outside 0..{self.n_positions - 1}: "
                f"{self.missing}."
            )
        if len(set(self.missing)) != len(self.missing):
            raise ValueError(f"WheelPattern.missing repeats a position: {self.missing}.")

    @property
    def n_teeth(self) -> int:
        """Number of physical teeth (edges per revolution)."""
        return self.n_positions - len(self.missing)

    @property
    def pitch_deg(self) -> float:
        """Angle between neighbouring positions (deg)."""
        return 360.0 / self.n_positions

    @property
    def tooth_position(self) -> np.ndarray:
        """Position (0..n_positions-1) of each tooth, [n_teeth] int."""
        gone = set(self.missing)
        return np.array([p for p in range(self.n_positions) if p not in gone], dtype=np.int64)

    @property
    def tooth_angle_deg(self) -> np.ndarray:
        """Nominal wheel angle of each tooth's edge from tooth 0 (deg), [n_teeth]."""
        return self.tooth_position * self.pitch_deg

    @property
    def gap_before(self) -> np.ndarray:
        """Missing positions just before each tooth (M_k), [n_teeth] int; 0 for a normal tooth."""
        pos = self.tooth_position
        step = (pos - np.roll(pos, 1)) % self.n_positions
        step[step == 0] = self.n_positions  # a one-tooth wheel: the whole turn is its gap
        return (step - 1).astype(np.int64)

    @property
    def has_gap(self) -> bool:
        return len(self.missing) > 0

    @classmethod
    def from_runs(cls, runs, name: str = "") -> "WheelPattern":
        """Pattern from runs `((teeth, missing), ...)`; tooth 0 starts the first run."""
        missing, pos = [], 0
        for teeth, gap in runs:
            if teeth < 1 or gap < 0:
                raise ValueError(
                    f"pattern runs need teeth >= 1 and missing >= 0 per run, got {tuple(runs)}."
                )
            pos += teeth
            missing.extend(range(pos, pos + gap))
            pos += gap
        return cls(n_positions=pos, missing=tuple(missing), name=name)


def wheel_pattern(spec) -> WheelPattern:
    """Parse a trigger-wheel pattern spec into a [`jaxengine.sensors.WheelPattern`][].

    **Arguments:**
    - `spec`: a `WheelPattern`, or a string: `"60-2"`, `"36-1"`, `"36-2-2-2"` (Subaru H4 layout),
      `"36-2-2-2-h6"`, `"36-2-1"`, `"360"` (no gap), or `"runs:13-2,16-2,1-2"`.

    **Raises:** `ValueError` naming the spec and the accepted grammar.

    !!! example
        ```python
        import jaxengine as je
        je.sensors.wheel_pattern("36-2-2-2").n_teeth       # 30
        ```
    """
    if isinstance(spec, WheelPattern):
        return spec
    if not isinstance(spec, str):
        raise ValueError(f"pattern must be a string or a WheelPattern, got {type(spec).__name__}.")
    s = spec.strip().lower()
    if s in _KNOWN_RUNS:
        return WheelPattern.from_runs(_KNOWN_RUNS[s], name=s)
    if s.startswith("runs:"):
        try:
            runs = tuple(tuple(int(v) for v in r.split("-")) for r in s[5:].split(","))
            if any(len(r) != 2 for r in runs):
                raise ValueError
        except ValueError:
            raise ValueError(
                f"pattern {spec!r}: runs must read 'runs:T-M,T-M,...'; use {_GRAMMAR}."
            )
        return WheelPattern.from_runs(runs, name=s)
    m = re.fullmatch(r"(\d+)(?:-(\d+))?", s)
    if m is None:
        raise ValueError(f"unknown pattern {spec!r}: use {_GRAMMAR}.")
    n, k = int(m.group(1)), int(m.group(2) or 0)
    if n < 2 or k >= n - 1:
        raise ValueError(
            f"pattern {spec!r}: need N >= 2 positions and at most N-2 missing teeth; "
            f"use {_GRAMMAR}."
        )
    return WheelPattern(n_positions=n, missing=tuple(range(n - k, n)), name=s)
