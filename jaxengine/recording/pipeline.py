"""From a raw bench recording to calibrated cycles: read, decode, phase, TDC, transducer, record.

The steps, each a public function of its own package:
1. read the file and name its channels (`read_recording`);
2. edges of the wheel voltage and their decoding (`je.sensors.decode_wheel_signal`, or
   `decode_encoder` with an index pulse); lost edges and a stalled engine are errors;
3. the 4-stroke phase from a cam channel or, for one cylinder, from the pressure
   (`je.sensors.stroke_phase_from_pressure`);
4. TDC and the transducer together (`tdc_calibration.calibrate_tdc_and_transducer`);
5. the `je.io.MeasuredResult` on the crank-angle grid (firing TDC = 0), with IMEP and peaks.
"""

import dataclasses
import os
import warnings
from typing import Any

import numpy as np

from jaxengine import sensors
from jaxengine.io import MeasuredResult, PressureCalibration
from jaxengine.simulator.spec import EngineSpec

from .blas_threads import blas_threads
from .errors import RecordingError
from .raw import RawRecording
from .read import read_recording
from .tdc_calibration import calibrate_tdc_and_transducer, looks_motored
from .wheel_checks import check_decoding


@dataclasses.dataclass(frozen=True)
class ImportOptions:
    """How to read and condition a recording (the `jaxengine import` flags).

    **Fields:**
    - `columns`, `channel_map`, `rate_hz`: as for `read_recording`.
    - `wheel`: the gap wheel's pattern ("60-2"); `encoder_lines` an N-line encoder instead, with
      an index channel when `index`.
    - `step_deg`: the crank-angle grid step (deg), -360..360.
    - `tdc_angle_deg`: the wheel angle of firing TDC when known (e.g. from a motored record of the
      same engine); None estimates it per recording.
    - `motored`: whether the records are motored (no combustion); None tells it from the pressure
      (`looks_motored`).
    - `pitch_errors`: learn the gap wheel's tooth errors from each record
      (`je.sensors.learn_pitch_errors`) and decode with them.
    - `min_cycles`: fewer whole cycles is an error.
    - `max_lost_fraction`: revolutions with lost or extra edges above this fraction is an error.
    - `shared_calibration`: which files of one `import_recordings` call share one TDC and one
      transducer gain, pooled over them: "per-folder" (default: one folder, the same channels),
      "all", or "none" (each its own); see `jaxengine.recording.shared_calibration`.

    !!! example
        ```python
        from jaxengine.recording import ImportOptions
        opts = ImportOptions(columns="time,wheel,pressure", step_deg=1.0)
        ```
    """

    columns: str | list[str] | None = None
    channel_map: Any = None
    rate_hz: float | None = None
    wheel: str = "60-2"
    encoder_lines: int | None = None
    index: bool = False
    step_deg: float = 0.5
    tdc_angle_deg: float | None = None
    motored: bool | None = None
    pitch_errors: bool = True
    min_cycles: int = 2
    max_lost_fraction: float = 0.1
    shared_calibration: str = "per-folder"


@dataclasses.dataclass(frozen=True)
class ImportedRecording:
    """One imported recording: its cycles, its calibration and what was found on the way.

    **Fields:** `path`; `result` (a `je.io.MeasuredResult`); `calibration` (a
    `je.io.PressureCalibration`); `info` (file, channels, roles, rate, edge and cycle counts,
    `motored`, the stroke-phase confidence: what `meta["records"]` keeps); `notes` (lines the CLI
    prints: guesses and warnings).
    """

    path: str
    result: MeasuredResult
    calibration: PressureCalibration
    info: dict[str, Any]
    notes: tuple[str, ...]

    def summary_line(self) -> str:
        """One line: file, cycles, mean rpm, TDC angle, gain, quality."""
        r, c, i = self.result, self.calibration, self.info
        valid = int(np.sum(r.cycle_valid))
        rpm = float(np.nanmean(r.mean_speed_rpm))
        imep = float(np.nanmean(np.where(r.cycle_valid[:, None], r.imep_pa, np.nan))) / 1e5
        kind = "motored" if i["motored"] else "fired"
        return (
            f"{os.path.basename(self.path)}: {valid}/{r.n_cycles} cycles, {rpm:.0f} rpm, {kind}, "
            f"TDC at {float(c.tdc_angle_deg):.2f} ± {float(c.tdc_angle_std_deg):.2f}° wheel "
            f"({i['tdc_method']}), "
            f"gain {float(c.pressure_gain_pa_per_v) / 1e5:.3g} ± "
            f"{float(c.pressure_gain_std_pa_per_v) / 1e5:.2g} bar/V, IMEP {imep:.2f} bar, "
            f"quality {i['quality']}"
        )


def _only(raw: RawRecording, roles: tuple[str, ...], what: str, fix: str) -> str:
    names = [n for role in roles for n in raw.with_role(role)]
    if not names:
        raise RecordingError(raw.path, f"no {what} channel", fix=fix)
    if len(names) > 1:
        raise RecordingError(
            raw.path,
            f"{len(names)} channels look like the {what}: {', '.join(names)}",
            fix="name the columns with --columns (e.g. time,wheel,pressure)",
        )
    return names[0]


def _decode(raw: RawRecording, options: ImportOptions, wheel: str):
    """(edge times, WheelDecoding) of the crank wheel or encoder channel."""
    x = raw.channels[wheel]
    if options.encoder_lines is None:
        _, dec = sensors.decode_wheel_signal(raw.time_s, x, options.wheel, channel=wheel)
        if not options.pitch_errors:
            return dec
        # the wheel's own tooth errors, learnt from this record with its ripple modelled (the
        # teeth next to the gap of a conditioned sensor read a whole degree off): without them the
        # speed on the grid spikes at the gap
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                pe = sensors.learn_pitch_errors(dec, options.wheel)
        except ValueError:
            return dec  # too short to learn from: uncorrected
        return sensors.decode_wheel(dec.time_s, options.wheel, pitch_error_deg=pe)
    index_times = None
    if options.index:
        index = _only(raw, ("index", "tdc"), "index pulse", "name it with --columns (…,index,…)")
        index_times = sensors.analog_edges(
            raw.time_s, raw.channels[index], polarity="rising", channel=index
        ).time_s
    edges = sensors.analog_edges(raw.time_s, x, polarity="rising", channel=wheel)
    return sensors.decode_encoder(edges.time_s, options.encoder_lines, index_times_s=index_times)


@dataclasses.dataclass(frozen=True)
class ConditionedRecording:
    """A recording read, decoded and phased, before TDC and the transducer are calibrated
    (what `condition_recording` returns): `raw`, the wheel's `decoding`, the `phase`, the pressure
    channel's name, `motored` (the pressure's shape shows no combustion) and `quality`."""

    raw: RawRecording
    decoding: Any
    phase: Any
    pressure: str
    motored: bool
    quality: str


def _read(source, options: ImportOptions) -> RawRecording:
    if isinstance(source, RawRecording):
        return source
    return read_recording(
        os.fspath(source),
        columns=options.columns,
        channel_map=options.channel_map,
        rate_hz=options.rate_hz,
    )


@blas_threads(1)  # small matrices between XLA programs: see blas_threads
def condition_recording(
    source: str | os.PathLike | RawRecording,
    spec: EngineSpec,
    options: ImportOptions = ImportOptions(),
) -> ConditionedRecording:
    """Read, decode and phase one recording (steps 1-3 of the module docstring).

    **Raises:** `RecordingError` naming the file and channel (see `import_recording`).

    !!! example
        ```python
        import os, tempfile
        import jaxengine as je
        from jaxengine.recording import condition_recording, synthetic_recording
        path = os.path.join(tempfile.mkdtemp(), "run.txt")
        synthetic_recording(je.presets.get("si-1cyl"), path, duration_s=0.2, heat_j=0.0)
        c = condition_recording(path, je.presets.get("si-1cyl"))
        c.motored, c.quality            # True, 'good'
        ```
    """
    if spec.geometry.n_cylinders != 1:
        raise ValueError(
            f"engine '{spec.name}' has {spec.geometry.n_cylinders} cylinders: importing handles "
            "single-cylinder recordings (the 4-stroke phase from the pressure) for now"
        )
    raw = _read(source, options)
    wheel = _only(
        raw, ("wheel", "encoder"), "crank wheel", "name it with --columns (time,wheel,pressure)"
    )
    pressure = _only(raw, ("pressure",), "pressure", "name it with --columns (time,wheel,pressure)")
    dec = _decode(raw, options, wheel)
    quality = check_decoding(raw, dec, wheel, max_lost_fraction=options.max_lost_fraction)
    try:
        phase = sensors.stroke_phase_from_pressure(dec, raw.time_s, raw.channels[pressure])
    except ValueError as e:
        raise RecordingError(raw.path, str(e), channel=pressure) from None
    if phase.confidence < 0.75 or phase.contrast < 0.1:
        raise RecordingError(
            raw.path,
            f"cannot tell the compression revolution from the gas-exchange one (agreement "
            f"{phase.confidence:.0%}, contrast {phase.contrast:.2f})",
            channel=pressure,
            fix="check the transducer; record a cam channel for the phase",
        )
    motored = options.motored
    if motored is None:
        motored = looks_motored(raw, dec, phase, pressure, spec)
    return ConditionedRecording(raw, dec, phase, pressure, motored, quality)


@blas_threads(1)
def calibrate_recording(
    cond: ConditionedRecording,
    spec: EngineSpec,
    options: ImportOptions = ImportOptions(),
    *,
    tdc_angle_deg: float | None = None,
    tdc_angle_std_deg: float = 0.0,
) -> ImportedRecording:
    """TDC, transducer and the calibrated cycles of a `condition_recording` result (steps 4-5).

    `tdc_angle_deg` (deg, with its uncertainty) imposes the wheel angle of TDC, e.g. the one
    found on motored records of the same engine; otherwise `options.tdc_angle_deg`, otherwise
    it is estimated on this recording.

    !!! example
        ```python
        import os, tempfile
        import jaxengine as je
        from jaxengine.recording import (calibrate_recording, condition_recording,
                                         synthetic_recording)
        spec = je.presets.get("si-1cyl")
        path = os.path.join(tempfile.mkdtemp(), "run.txt")
        synthetic_recording(spec, path, duration_s=0.2, heat_j=0.0, tdc_wheel_deg=84.0)
        rec = calibrate_recording(condition_recording(path, spec), spec)
        float(rec.calibration.tdc_angle_deg)   # ~81.3: TDC 84 deg after tooth 0's start,
        ```                                    # 81.3 after its falling flank (the one decoded)
    """
    raw, pressure = cond.raw, cond.pressure
    tdc = options.tdc_angle_deg if tdc_angle_deg is None else tdc_angle_deg
    grid = np.arange(-360.0, 360.0, float(options.step_deg))
    cal = calibrate_tdc_and_transducer(
        raw,
        cond.decoding,
        cond.phase,
        pressure,
        spec,
        grid,
        motored=cond.motored,
        tdc_angle_deg=tdc,
        tdc_angle_std_deg=tdc_angle_std_deg,
    )
    dec = cond.decoding
    info = {
        "file": os.path.abspath(raw.path),
        "name": os.path.basename(raw.path),
        "channels": dict(raw.roles),
        "columns": {k: str(v) for k, v in raw.columns.items()},
        "units": dict(raw.units),
        "roles_guessed": bool(raw.guessed),
        "rate_hz": float(raw.rate_hz),
        "n_edges": int(np.sum(dec.tooth_index >= 0)),
        "n_revolutions": int(np.size(dec.revolution_edges)),
        "stroke_phase_confidence": float(cond.phase.confidence),
        "motored": bool(cond.motored),
        "tdc_from": "this record" if tdc is None else "given",
        "tdc_method": cal.tdc_method,
        "quality": cond.quality,
    }
    n_cycles = int(np.sum(cal.result.cycle_valid))
    if n_cycles < options.min_cycles:
        raise RecordingError(
            raw.path,
            f"only {n_cycles} whole calibrated cycle(s) (need {options.min_cycles})",
            channel=pressure,
            fix="record longer, or check the wheel and pressure channels",
        )
    return ImportedRecording(
        path=raw.path,
        result=cal.result,
        calibration=cal.calibration,
        info=info,
        notes=tuple(raw.notes) + cal.notes,
    )


def import_recording(
    source: str | os.PathLike | RawRecording,
    spec: EngineSpec,
    options: ImportOptions = ImportOptions(),
) -> ImportedRecording:
    """Import one raw recording of `spec`'s engine into calibrated cycles
    (`condition_recording`, then `calibrate_recording`).

    **Arguments:**
    - `source`: the file (any format `read_recording` reads) or a `RawRecording` already read.
    - `spec`: the engine (its geometry gives the volume for TDC and pegging); see
      `engine_for_recording`.
    - `options`: an `ImportOptions`.

    **Returns:** an `ImportedRecording`.

    **Raises:** `RecordingError`, one line naming the file and channel: no wheel or pressure
    channel, lost edges, a stalled engine, fewer than `min_cycles` cycles, no compression, a
    4-stroke phase that cannot be told, a TDC or calibration that cannot be found.

    !!! example
        ```python
        import os, tempfile
        from jaxengine.recording import engine_for_recording, import_recording, synthetic_recording
        spec = engine_for_recording(cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84,
                                    compression_ratio=8.5)
        path = os.path.join(tempfile.mkdtemp(), "run.txt.gz")
        synthetic_recording(spec, path, speed_rpm=3000.0, duration_s=0.25, heat_j=0.0)
        rec = import_recording(path, spec)
        rec.summary_line()     # 'run.txt.gz: 5/5 cycles, 3000 rpm, motored, TDC at 81.3 ...'
        ```
    """
    return calibrate_recording(condition_recording(source, spec, options), spec, options)
