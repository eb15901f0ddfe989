"""Imported real records (`jaxengine import`) as the virtual sensors' verbs read them: one entry
per record, whether its TDC and gain were calibrated, and the layout a model trained on them is
bound to (engine, cylinders, wheel, recording rate, crank-angle grid).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from jaxengine.cli.common import plural


@dataclasses.dataclass(frozen=True)
class MeasuredEntry:
    """One record of an imported dataset: `name` ("rec.h5 record 0 (run.txt)"), `result` (its
    `je.io.MeasuredResult`, no entry axis), `problem` (why its TDC or gain is not calibrated, or
    None) and `rate_hz` (its recording's sample rate, Hz; NaN when the import did not say)."""

    name: str
    result: object
    problem: str | None
    rate_hz: float


def is_measured(ds) -> bool:
    """Whether a `je.io.Dataset` holds imported records (a `je.io.MeasuredResult`)."""
    from jaxengine import io

    return isinstance(ds.result, io.MeasuredResult)


def calibration_problem(cal: dict, result) -> str | None:
    """Why a record's pressure is not calibrated (TDC or gain not found), or None.

    `cal`: its `ds.meta["calibration"]` values (no entry axis); `result`: its record.

    !!! example
        ```python
        import numpy as np
        from jaxengine.cli.measured_data import calibration_problem
        calibration_problem({"tdc_angle_deg": np.nan, "pressure_gain_pa_per_v": 2.6e6}, None)
        # 'TDC not calibrated (tdc_angle_deg is nan)'
        ```
    """
    tdc = float(np.asarray(cal.get("tdc_angle_deg", np.nan)))
    gain = float(np.asarray(cal.get("pressure_gain_pa_per_v", np.nan)))
    if not math.isfinite(tdc):
        return f"TDC not calibrated (tdc_angle_deg is {tdc:g})"
    if not (math.isfinite(gain) and gain > 0.0):
        return f"transducer gain not calibrated (pressure_gain_pa_per_v is {gain:g})"
    if result is not None:
        p = np.asarray(result.pressure)[np.asarray(result.cycle_valid, bool)]
        if not np.isfinite(p).any():
            return "no calibrated pressure in any valid cycle"
    return None


def measured_entries(path: Path, ds) -> list[MeasuredEntry]:
    """The records of an imported dataset, each with its calibration problem and rate."""
    import jax

    cal = ds.meta.get("calibration") or {}
    infos = ds.meta.get("records") or []
    n = int(np.shape(ds.result.cycle_valid)[0])
    out = []
    for i in range(n):
        res = jax.tree.map(lambda a, i=i: np.asarray(a)[i], ds.result)
        c = {k: np.asarray(v)[i] for k, v in cal.items()}
        info = infos[i] if i < len(infos) else {}
        label = f"{path} record {i}" + (f" ({info['name']})" if info.get("name") else "")
        problem = calibration_problem(c, res) if cal else "no calibration stored"
        out.append(MeasuredEntry(label, res, problem, float(info.get("rate_hz", math.nan))))
    return out


def check_calibrated(entries, *, uncalibrated: bool = False, verb: str = "predict") -> bool:
    """Whether every record is calibrated; ValueError naming the first record that is not and
    why, unless `uncalibrated` (then False: the caller scores in volts)."""
    bad = [e for e in entries if e.problem]
    if bad and not uncalibrated:
        e = bad[0]
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        fix = (
            "re-import it with --tdc-deg (the wheel angle of TDC, e.g. from a motored record)"
            if e.problem.startswith("TDC")
            else "re-import it with the pressure channel checked (--columns, --channel-map)"
        )
        if verb == "predict":
            fix += ", or give --uncalibrated to score it in volts"
        raise ValueError(f"--data {e.name}{more}: {e.problem}; {fix}")
    return not bad


def wheel_pattern(tooth_angle_deg) -> str:
    """The gap wheel ("60-2") of a record's decoded tooth angles (deg, continuous), or "".

    !!! example
        ```python
        import numpy as np
        from jaxengine.cli.measured_data import wheel_pattern
        teeth = np.array([a + 360 * r for r in range(3) for a in range(0, 348, 6)], float)
        wheel_pattern(teeth)   # '60-2'
        ```
    """
    a = np.asarray(tooth_angle_deg, np.float64)
    d = np.diff(a[np.isfinite(a)])
    d = d[d > 0]
    if d.size < 4:
        return ""
    pitch = float(np.median(d))
    positions = int(round(360.0 / pitch))
    gaps = d[d > 1.5 * pitch]
    missing = int(round(float(np.median(gaps)) / pitch)) - 1 if gaps.size else 0
    return f"{positions}-{missing}"


def measured_layout(path: Path, ds, entries) -> dict:
    """`je.io.layout` of an imported dataset, with its `wheel` (from the tooth angles) and its
    `recording_rate_hz` (Hz; ValueError naming the records when they differ)."""
    from jaxengine import io

    out = io.layout(ds)
    wheel = wheel_pattern(entries[0].result.tooth_angle_deg) if entries else ""
    if wheel:
        out["wheel"] = wheel
    rates = sorted({e.rate_hz for e in entries if math.isfinite(e.rate_hz)})
    if len(rates) > 1:
        raise ValueError(
            f"--data {path}: records sampled at {', '.join(f'{r:g}' for r in rates)} Hz; "
            "give records of one rate (import each rate into its own file)"
        )
    if rates:
        out["recording_rate_hz"] = rates[0]
    return out


# What a model trained on imported records is bound to, beyond `je.io.LAYOUT_FIELDS`.
RATE_FIELDS = ("recording_rate_hz",)
GRID_FIELDS = ("crank_step_deg", "samples_per_cycle")


def load_measured(path: Path):
    """(dataset, entries, layout) of an imported dataset file, or None when `path` is another
    kind of data (a simulated dataset, a record file)."""
    import jaxengine as je

    try:
        ds = je.io.load(path)
    except Exception:  # not a dataset (a record file): the caller reads it its way
        return None
    if not is_measured(ds):
        return None
    entries = measured_entries(path, ds)
    return ds, entries, measured_layout(path, ds, entries)


def record_cycles(entry: MeasuredEntry, cylinder: int, *, calibrated: bool = True):
    """(crank_angle_deg [n_angles], volume [n_angles], pressure_true [n_cycles, n_angles] Pa (V
    when not `calibrated`: the transducer's signal), cycle_valid [n_cycles]) of one record."""
    r = entry.result
    n_cyl = int(np.shape(r.pressure)[1])
    if not 0 <= cylinder < n_cyl:
        raise ValueError(
            f"--cylinder {cylinder}: {entry.name}'s engine has {plural(n_cyl, 'cylinder')} "
            f"(0..{n_cyl - 1})"
        )
    field = r.pressure if calibrated else r.pressure_voltage
    p = np.asarray(field, np.float64)[:, cylinder]
    valid = np.asarray(r.cycle_valid, bool)
    if not calibrated and entry.problem:  # the import marks uncalibrated cycles invalid
        valid = np.all(np.isfinite(p), axis=1)
    theta = np.asarray(r.crank_angle_deg, np.float64)
    return theta, np.asarray(r.volume, np.float64)[cylinder], p, valid


def records_mean_cycle(entries, cylinder: int = 0) -> np.ndarray:
    """The mean of the valid, finite calibrated cycles (Pa, [n_angles]) of imported records
    `entries` (B1 when they are one operating point's).

    !!! example
        ```python
        import os, tempfile, jaxengine as je
        from jaxengine.cli.measured_data import records_mean_cycle, reference_entries
        from jaxengine.recording import import_recordings, records_dataset, synthetic_recording
        spec = je.presets.get("si-1cyl")
        d = tempfile.mkdtemp()
        synthetic_recording(spec, path=os.path.join(d, "run.txt"), duration_s=0.4)
        done, _ = import_recordings([os.path.join(d, "run.txt")], spec)
        je.io.save(os.path.join(d, "ref.h5"), records_dataset(done, spec))
        entries = reference_entries([os.path.join(d, "ref.h5")])
        records_mean_cycle(entries).shape     # (1440,)
        ```
    """
    from estimators.baselines import mean_cycle

    cycles = [record_cycles(e, cylinder) for e in entries]
    return mean_cycle([c[2] for c in cycles], [c[3] for c in cycles])


def reference_entries(paths, option: str = "--reference") -> list[MeasuredEntry]:
    """The calibrated imported records of `paths` (records of an operating point whose mean a
    virtual sensor is put on); ValueError naming the file or record and the fix; example at
    `records_mean_cycle`."""
    entries = []
    for path in paths:
        if not Path(path).is_file():
            raise ValueError(f"{option} {path}: no such file")
        m = load_measured(path)
        if m is None:
            raise ValueError(f"{option} {path}: not imported records (`jaxengine import`)")
        for e in m[1]:
            if e.problem:
                raise ValueError(
                    f"{option} {e.name}: {e.problem}; the reference is read from the calibrated "
                    "pressure: re-import it calibrated or leave it out"
                )
        entries += m[1]
    return entries
