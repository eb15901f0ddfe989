"""Angle-domain recordings imported: TDC, pegging and calibrated cycles (`read_angle_recording`).

The file's angle zero need not be firing TDC: TDC is found as for a time-domain recording
(`tdc_calibration`), on the file's angle instead of the wheel's. A first TDC from the file's zero
when the compression peak lies where it would for it (-5..35 deg after a multiple of 360 deg),
else from the peak; then the thermodynamic method (`je.analysis.tdc_estimate`, with its loss
angle) and pegging alternate until TDC moves by under 0.02 deg. Where it refuses a trace, the
first TDC stays (said in the notes). Of several files, the motored ones give their TDC to the
fired ones whose compression peak agrees with it (the same indicating set-up):
`jaxengine.recording.angle_batch`.

The pressure: a pressure unit is taken as absolute and checked (`je.analysis.check_pressure_
levels`), a polytropic pegging offset reported beside it; a trace that is not absolute (or
`absolute=False`) is pegged on its compression; volts (no gain) get the transducer calibration
of the time-domain import (`je.analysis.calibrate_transducer`, whole cycles only).
"""

import dataclasses
import os

import numpy as np

from jaxengine import analysis
from jaxengine.io import MeasuredResult, PressureCalibration
from jaxengine.physics import kinematics
from jaxengine.simulator.spec import EngineSpec

from .angle_axis import AngleRecording
from .errors import RecordingError
from .pipeline import ImportedRecording


PA_PER_UNIT = {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "bar": 1e5, "mbar": 1e2, "psi": 6894.757}
"""Pascal per unit of a pressure channel."""
_PEG_WINDOW = (-100.0, -65.0)
_N_CHECK = 1.32  # the polytropic index of the pegging check (Hohenberg's)


@dataclasses.dataclass(frozen=True)
class AngleOptions:
    """How to import angle-domain files (the `jaxengine import` flags for them).

    **Fields:** `columns`, `channel_map` (as for `read_angle_recording`); `angle_zero_deg` the
    file angle of firing TDC when known (None: found); `speed_rpm` (rpm; None: the map's, else
    unknown, NaN); `absolute` whether the pressure is absolute (None: a pressure unit is, unless
    its levels say otherwise); `step_deg` the grid step of whole cycles (deg; None: the file's);
    `motored` (None: told from the pressure).

    !!! example
        ```python
        from jaxengine.recording.angle_import import AngleOptions
        AngleOptions(columns="angle,pressure*", speed_rpm=1800.0)
        ```
    """

    columns: str | list[str] | None = None
    channel_map: object = None
    angle_zero_deg: float | None = None
    speed_rpm: float | None = None
    absolute: bool | None = None
    step_deg: float | None = None
    motored: bool | None = None


def _volume(spec: EngineSpec, grid) -> np.ndarray:
    g = spec.geometry
    return np.asarray(
        kinematics.volume(
            np.asarray(grid, np.float64),
            bore=float(g.bore),
            stroke=float(g.stroke),
            conrod=float(g.conrod),
            compression_ratio=float(g.compression_ratio),
            pin_offset=float(g.pin_offset),
        ),
        np.float64,
    )


def _on_grid(rec: AngleRecording, tdc: float, step: float | None):
    """(grid [n] deg after firing TDC, values [n_cycles, n]) for TDC at file angle `tdc`."""
    if not rec.full:
        return rec.angle_deg - tdc, rec.values
    step = rec.step_deg if step is None else float(step)
    grid = np.arange(-360.0, 360.0 - 0.5 * step, step)
    at = tdc + grid
    vals = np.stack([np.interp(at, rec.angle_deg, row, period=720.0) for row in rec.values])
    return grid, vals


def _first_tdc(rec: AngleRecording, motored: bool) -> tuple[float, str]:
    """(file angle of a first TDC, the method it stands for)."""
    typical = np.nanmedian(rec.values, axis=0)
    peak = float(rec.angle_deg[int(np.nanargmax(typical))])
    zero = 360.0 * round(peak / 360.0)
    if -5.0 <= peak - zero <= 35.0:
        return zero, "file zero"
    return peak - (0.5 if motored else 15.0), "pressure peak"


def _looks_motored(p, grid) -> bool:
    d = np.arange(80.0, 121.0, 5.0)
    d = d[(d <= grid[-1]) & (-d >= grid[0])]
    if d.size == 0:
        return False
    after = np.stack([np.interp(x, grid, c) for c in p for x in d])
    before = np.stack([np.interp(-x, grid, c) for c in p for x in d])
    ratio = np.nanmedian(after / np.where(before > 0, before, np.nan))
    return bool(ratio < 1.2)


@dataclasses.dataclass(frozen=True)
class _Pegged:
    p: np.ndarray
    gain: float
    offset: np.ndarray  # in the file's unit: p = gain * (values - offset)
    n: float
    pegged: bool
    check_offset_pa: float


def _peg(rec: AngleRecording, vals, grid, vol, cr, absolute, path) -> _Pegged:
    if rec.unit == "V":
        if not rec.full:
            raise RecordingError(
                path,
                "a voltage over a window: its gain cannot be found without the exhaust stroke",
                channel=rec.pressure,
                fix="give the unit and gain in the channel map (e.g. unit = 'bar', gain = 20)",
            )
        tc = analysis.calibrate_transducer(vals, grid, vol, compression_ratio=cr)
        if not bool(tc.ok):
            raise RecordingError(
                path,
                "transducer calibration failed: " + analysis.CALIBRATION_REASONS[int(tc.reason)],
                channel=rec.pressure,
            )
        off = np.asarray(tc.offset_v, np.float64)
        p = float(tc.gain_pa_per_v) * (vals - off[:, None])
        return _Pegged(p, float(tc.gain_pa_per_v), off, float(tc.polytropic_exponent), True, 0.0)
    gain = PA_PER_UNIT[rec.unit]
    p = gain * vals
    lo = max(_PEG_WINDOW[0], float(grid[0]) + 5.0)
    window = (lo, max(_PEG_WINDOW[1], lo + 20.0))
    check, _ = analysis.pegging_offset(p, vol, grid, window_deg=window, polytropic_index=_N_CHECK)
    check = np.asarray(check, np.float64)
    if absolute is None:
        try:
            analysis.check_pressure_levels(p, grid, channel=rec.pressure)
            absolute = True
        except ValueError:
            absolute = False
    if absolute:
        zero = np.zeros(p.shape[0])
        return _Pegged(p, gain, zero, float("nan"), False, float(np.nanmedian(check)))
    # one polytropic index for all cycles (fitted on the mean cycle), each cycle its offset
    _, n = analysis.pegging_offset(np.nanmean(p, axis=0), vol, grid, window_deg=window)
    off, _ = analysis.pegging_offset(p, vol, grid, window_deg=window, polytropic_index=float(n))
    off = np.asarray(off, np.float64)
    return _Pegged(p + off[:, None], gain, -off / gain, float(n), True, float(np.nanmedian(off)))


def _tdc_offset(p, vol, grid, search) -> tuple[float, float, float]:
    """(offset deg, its standard error, loss angle deg) of the cycles' mean (the cycles of one
    file share their angle axis, and the mean's noise is sqrt(n) times lower: on the depcik
    motored file half the single cycles are refused for noise), else the median over the
    cycles; the error from the cycles' spread."""
    n = p.shape[0]
    mean = np.nanmean(p, axis=0)[None]
    # padded with NaN cycles (flagged, not fitted) to a multiple of 16: one compiled program
    # for files of 1 to 15 cycles
    rows = np.concatenate([mean, p])
    padded = np.concatenate([rows, np.full(((-(n + 1)) % 16, p.shape[1]), np.nan)])
    est = analysis.tdc_estimate(
        padded, vol, grid, search_deg=search, loss_angle_range_deg=(-1.0, 3.0)
    )
    ok = np.asarray(est.ok)[: n + 1]
    offset = np.asarray(est.offset_deg)[: n + 1]
    loss_all = np.asarray(est.loss_angle_deg)[: n + 1]
    d = offset[1:][ok[1:]]
    if ok[0]:
        med, loss = float(offset[0]), float(loss_all[0])
    elif d.size:
        losses = loss_all[1:][ok[1:]]
        losses = losses[np.isfinite(losses)]
        med, loss = float(np.median(d)), float(np.median(losses)) if losses.size else np.nan
    else:
        return float("nan"), float("nan"), float("nan")
    if d.size < 3:
        return med, float(np.asarray(est.mean_std_deg)), loss
    return med, 1.25 * 1.4826 * float(np.median(np.abs(d - np.median(d)))) / np.sqrt(d.size), loss


def calibrate_angle_recording(
    rec: AngleRecording,
    spec: EngineSpec,
    options: AngleOptions = AngleOptions(),
    *,
    tdc_deg: float | None = None,
    tdc_std_deg: float = 0.0,
    tdc_from: str = "given",
) -> ImportedRecording:
    """TDC, pegging and the calibrated cycles (Pa, firing TDC = 0) of an `AngleRecording`.

    `tdc_deg` (file angle, with its uncertainty; `tdc_from` says whose) imposes TDC, else
    `rec.angle_zero_deg`, else it is found (module text). Returns an `ImportedRecording` whose
    `calibration.tdc_angle_deg` is the file angle of firing TDC.

    **Raises:** `RecordingError` naming the file and channel when the levels are implausible.

    !!! example
        ```python
        import numpy as np
        import jaxengine as je
        from jaxengine.recording.angle_axis import read_angle_recording
        from jaxengine.recording.angle_import import calibrate_angle_recording
        from jaxengine.recording.synthetic_angle import write_angle_recording
        import os, tempfile
        spec = je.presets.get("si-1cyl")
        path = os.path.join(tempfile.mkdtemp(), "motored.txt")
        write_angle_recording(spec, path, heat_j=0.0, tdc_file_deg=2.0)
        rec = calibrate_angle_recording(read_angle_recording(path), spec)
        float(rec.calibration.tdc_angle_deg)          # ~2.0: TDC at file angle 2 deg
        ```
    """
    path = rec.path
    cr = float(spec.geometry.compression_ratio)
    given = next(
        (x for x in (tdc_deg, options.angle_zero_deg, rec.angle_zero_deg) if x is not None), None
    )
    motored = options.motored
    tdc, first = _first_tdc(rec, bool(motored))
    if motored is None:
        grid, vals = _on_grid(rec, tdc if given is None else given, options.step_deg)
        scale = 1.0 if rec.unit == "V" else PA_PER_UNIT[rec.unit]
        motored = _looks_motored(scale * vals - np.nanmin(scale * vals) + 1e5, grid)
        tdc, first = _first_tdc(rec, motored)
    notes: list[str] = list(rec.notes)
    method, std, loss = first, float("nan"), float("nan")
    if given is not None:
        tdc, method, std = float(given), "given", float(tdc_std_deg)
    search = 3.0 if motored else (5.0 if first == "file zero" else 25.0)
    for _ in range(1 if given is not None else 6):
        grid, vals = _on_grid(rec, tdc, options.step_deg)
        vol = _volume(spec, grid)
        peg = _peg(rec, vals, grid, vol, cr, options.absolute, path)
        if given is not None:
            break
        delta, std, loss_now = _tdc_offset(peg.p, vol, grid, search)
        if not np.isfinite(delta):
            if method != first:  # refused after it moved: back to the first TDC
                tdc, _ = _first_tdc(rec, motored)
                grid, vals = _on_grid(rec, tdc, options.step_deg)
                vol = _volume(spec, grid)
                peg = _peg(rec, vals, grid, vol, cr, options.absolute, path)
            method, std = first, 1.0 if first == "file zero" else 6.0
            notes.append(f"thermodynamic TDC refused: TDC from the {first} ± {std:.0f} deg")
            break
        method, loss = "thermodynamic", loss_now
        tdc, search = tdc - delta, 3.0  # grid angle theta is truly theta + delta after TDC
        if abs(delta) < 0.02:
            grid, vals = _on_grid(rec, tdc, options.step_deg)
            vol = _volume(spec, grid)
            peg = _peg(rec, vals, grid, vol, cr, options.absolute, path)
            break
    try:
        analysis.check_pressure_levels(peg.p, grid, channel=rec.pressure)
    except ValueError as e:
        raise RecordingError(path, f"after calibration: {e}", channel=rec.pressure) from None
    if not peg.pegged and abs(peg.check_offset_pa) > 0.5e5:
        notes.append(
            f"absolute pressure {peg.check_offset_pa / 1e5:+.2f} bar off a polytropic "
            f"compression (n {_N_CHECK}): check its pegging (or pass --relative)"
        )
    result = _record(rec, peg.p, vals, grid, vol)
    calibration = PressureCalibration(
        tdc_angle_deg=np.float64(tdc),
        tdc_angle_std_deg=np.float64(std),
        loss_angle_deg=np.float64(loss if motored else np.nan),
        pressure_gain_pa_per_v=np.float64(peg.gain),
        pressure_gain_std_pa_per_v=np.float64(0.0),
        pressure_offset_v=np.asarray(peg.offset, np.float64),
        pressure_offset_std_v=np.zeros(rec.n_cycles),
        polytropic_exponent=np.float64(peg.n),
    )
    info = {
        "file": os.path.abspath(path),
        "name": os.path.basename(path),
        "domain": "angle",
        "channels": {"angle": "angle", rec.pressure: "pressure"},
        "units": {rec.pressure: rec.unit},
        "roles_guessed": bool(rec.guessed),
        "angle_step_deg": float(rec.step_deg),
        "window_deg": [float(grid[0]), float(grid[-1])],
        "partial": not rec.full,
        "speed_rpm": float(rec.speed_rpm),
        "speed_from": "given" if np.isfinite(rec.speed_rpm) else "unknown",
        "motored": bool(motored),
        "tdc_from": "this record" if given is None else tdc_from,
        "tdc_method": method,
        "pegged": bool(peg.pegged),
        "polytropic_offset_pa": float(peg.check_offset_pa),
        "quality": "good",
    }
    return ImportedRecording(path, result, calibration, info, tuple(notes))


def _record(rec: AngleRecording, p, vals, grid, vol) -> MeasuredResult:
    n_cyc = p.shape[0]
    pmax, pdeg = (np.asarray(x) for x in analysis.peak_pressure(p, grid))
    imep = np.asarray(analysis.imep(p, vol))
    omega = 2.0 * np.pi * rec.speed_rpm / 60.0
    cycle_s = 120.0 / rec.speed_rpm
    span_s = np.deg2rad(float(grid[-1] - grid[0]) + float(grid[1] - grid[0])) / omega
    duration = np.full(n_cyc, cycle_s if rec.full else span_s)
    valid = np.all(np.isfinite(p), axis=-1) & (pmax > 2.5 * np.nanmin(p, axis=-1))
    return MeasuredResult(
        crank_angle_deg=np.asarray(grid, np.float64),
        pressure=p[:, None, :],
        pressure_voltage=np.asarray(vals, np.float64)[:, None, :],
        omega=np.full(p.shape, omega),
        volume=vol[None, :],
        time=np.broadcast_to(np.deg2rad(grid - grid[0]) / omega, p.shape).copy(),
        cycle_start_s=np.arange(n_cyc) * cycle_s,
        cycle_duration_s=duration,
        mean_speed_rpm=np.full(n_cyc, rec.speed_rpm),
        imep_pa=imep[:, None],
        pmax_pa=pmax[:, None],
        pmax_deg=pdeg[:, None],
        cycle_valid=valid,
        cylinder_phase_deg=np.zeros(1),
        tooth_time_s=np.zeros(0),
        tooth_angle_deg=np.zeros(0),
    )
