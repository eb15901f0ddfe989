"""TDC and the pressure transducer of one recording, found together, and its calibrated cycles.

TDC needs the absolute pressure (the thermodynamic method reads the heat release) and the
pegging needs TDC (its compression window is in crank angle), so the two alternate: a first TDC
at the compression revolution's pressure peak, then transducer -> TDC -> transducer until TDC
moves by under 0.02 deg. The loss angle (the motored peak leads TDC through heat loss and
blow-by) is the model's, reported with the result.
"""

import dataclasses
import functools

import jax
import numpy as np

from jaxengine import analysis, sensors
from jaxengine.io import MeasuredResult, PressureCalibration
from jaxengine.physics import kinematics
from jaxengine.simulator.spec import EngineSpec

from .errors import RecordingError
from .raw import RawRecording


# A first TDC within this many degrees of the peak: the first search is this wide.
_FIRST_SEARCH_DEG = 25.0
_ITERATIONS = 6
# Where the compression peak lies after TDC (deg) and its spread, for a first TDC: motored, the
# loss angle (heat loss, blow-by); fired, MBT-like phasing at 10-20 deg after TDC.
_PEAK_AFTER_TDC_MOTORED = (0.0, 1.0)
_PEAK_AFTER_TDC_FIRED = (15.0, 6.0)


@dataclasses.dataclass(frozen=True)
class CalibratedCycles:
    """What `calibrate_tdc_and_transducer` returns: the record, its calibration, whether it is
    motored, how TDC was found ("thermodynamic", "pressure peak" when the thermodynamic method
    refused the trace, "given"), and notes for the user."""

    result: MeasuredResult
    calibration: PressureCalibration
    motored: bool
    tdc_method: str
    notes: tuple[str, ...]


def _volume(spec: EngineSpec, grid):
    g = spec.geometry
    geometry = (g.bore, g.stroke, g.conrod, g.compression_ratio, g.pin_offset)
    grid = np.asarray(grid, np.float64)
    return _volume_of(tuple(float(x) for x in geometry), grid.tobytes()).copy()


@functools.lru_cache(maxsize=16)
def _volume_of(geometry: tuple[float, ...], grid: bytes) -> np.ndarray:
    # one per engine and grid: a batch import asks for the same volume for every record
    bore, stroke, conrod, compression_ratio, pin_offset = geometry
    return np.asarray(
        kinematics.volume(
            np.frombuffer(grid, np.float64),
            bore=bore,
            stroke=stroke,
            conrod=conrod,
            compression_ratio=compression_ratio,
            pin_offset=pin_offset,
        ),
        np.float64,
    )


def _on_grid(raw, dec, phase, tdc_wheel_deg, u, grid):
    # firing TDC is the wheel angle tdc_wheel_deg nearest the compression peak (phase_angles)
    cycle = sensors.phase_angles(dec, phase, tdc_wheel_deg=tdc_wheel_deg % 360.0)
    angle = cycle.crank_angle_deg + 720.0 * cycle.cycle
    known = np.isfinite(angle) & (dec.tooth_index >= 0)
    return sensors.resample_to_angle(raw.time_s, u, dec.time_s[known], angle[known], grid)


def compression_peak_deg(phase) -> float:
    """Wheel angle (deg, 0..360) of the compression revolutions' pressure peak: their circular
    median (a first TDC: at TDC when motored, 5-25 deg after it when fired)."""
    firing = (phase.revolution % 2) == phase.firing_parity
    at = np.asarray(phase.peak_wheel_deg)[firing]
    at = at[np.isfinite(at)]
    if not at.size:
        return float("nan")
    # a circular median: the angles about the first one, so 359 and 1 deg average to 0
    rel = (at - at[0] + 180.0) % 360.0 - 180.0
    return float((at[0] + np.median(rel)) % 360.0)


def calibrate_tdc_and_transducer(
    raw: RawRecording,
    dec,
    phase,
    pressure: str,
    spec: EngineSpec,
    grid,
    *,
    motored: bool,
    tdc_angle_deg: float | None = None,
    tdc_angle_std_deg: float = 0.0,
) -> CalibratedCycles:
    """TDC (wheel angle), transducer gain and per-cycle offset of `raw`'s channel `pressure`,
    and its cycles on `grid` (deg, firing TDC = 0) in Pa.

    **Arguments:** the recording, its `je.sensors.WheelDecoding` `dec` and `StrokePhase` `phase`,
    the pressure channel's name, the engine `spec`, the grid [n] (deg), whether the record is
    `motored` (`looks_motored`), and `tdc_angle_deg` (with its uncertainty) to impose a known
    wheel angle of TDC (then only the transducer is fitted).

    **Raises:** `RecordingError` naming the channel when TDC or the transducer cannot be found,
    with the reason the analysis gave.
    """
    u = raw.channels[pressure]
    vol = _volume(spec, grid)
    cr = float(spec.geometry.compression_ratio)
    fixed = tdc_angle_deg is not None
    peak = compression_peak_deg(phase)
    if not np.isfinite(peak):
        raise RecordingError(
            raw.path,
            "no pressure peak in the compression revolutions",
            channel=pressure,
            fix="check the transducer channel",
        )
    # the provisional TDC from the peak: a motored peak leads TDC by the loss angle, a fired one
    # follows it by about 15 deg (MBT phasing); the spread of both is the uncertainty
    lead, lead_std = _PEAK_AFTER_TDC_MOTORED if motored else _PEAK_AFTER_TDC_FIRED
    provisional = (peak - lead) % 360.0
    if not fixed:
        provisional, lead = _first_calibratable(
            raw, dec, phase, peak, lead, motored, u, grid, vol, cr, pressure
        )
    tdc = float(tdc_angle_deg) % 360.0 if fixed else provisional
    notes: list[str] = []
    method = "given" if fixed else "thermodynamic"
    tdc_std = float(tdc_angle_std_deg) if fixed else float("nan")
    est = None
    # a motored peak is within the loss angle of TDC; a fired one may be far from it
    search = 3.0 if motored else _FIRST_SEARCH_DEG
    for _ in range(1 if fixed else _ITERATIONS):
        cyc, tc, p = _calibrated(raw, dec, phase, tdc, u, grid, vol, cr, pressure)
        if fixed:
            break
        est = _tdc_estimate(p, vol, grid, search)
        delta, tdc_std = _pooled(est)
        if not np.isfinite(delta):
            reason = "; ".join(sorted(set(est.messages()) - {"ok"}))
            notes.append(
                f"thermodynamic TDC refused ({reason}): TDC from the pressure peak, "
                f"{lead:+.0f} ± {lead_std:.0f} deg (refine it with `jaxengine fit twin`)"
            )
            method, tdc, tdc_std, est = "pressure peak", provisional, lead_std, None
            cyc, tc, p = _calibrated(raw, dec, phase, tdc, u, grid, vol, cr, pressure)
            break
        # grid angle theta is truly theta + delta after TDC: TDC lies delta later on the wheel
        tdc = (tdc - delta) % 360.0
        search = 3.0
        if abs(delta) < 0.02:
            cyc, tc, p = _calibrated(raw, dec, phase, tdc, u, grid, vol, cr, pressure)
            break
    try:
        analysis.check_pressure_levels(p[np.asarray(tc.cycle_ok)], grid, channel=pressure)
    except ValueError as e:
        raise RecordingError(raw.path, f"after calibration: {e}", channel=pressure) from None
    result = _record(raw, dec, cyc, p, vol, grid, tc)
    calibration = PressureCalibration(
        tdc_angle_deg=np.float64(tdc),
        tdc_angle_std_deg=np.float64(tdc_std),
        loss_angle_deg=np.float64(
            np.nanmean(np.asarray(est.loss_angle_deg)) if est is not None and motored else np.nan
        ),
        pressure_gain_pa_per_v=np.float64(tc.gain_pa_per_v),
        pressure_gain_std_pa_per_v=np.float64(tc.gain_std),
        pressure_offset_v=np.asarray(tc.offset_v, np.float64),
        pressure_offset_std_v=np.asarray(tc.offset_std, np.float64),
        polytropic_exponent=np.float64(tc.polytropic_exponent),
    )
    return CalibratedCycles(result, calibration, motored, method, tuple(notes))


def _first_calibratable(raw, dec, phase, peak, lead, motored, u, grid, vol, cr, pressure):
    """(TDC, lead): the first TDC from the peak whose compression window the transducer fit
    accepts, trying the modelled lead first and then others (a distorted or lagging trace moves
    the peak): a pegging on the wrong window is refused, not returned."""
    tries = (lead, lead - 1.0, lead + 1.0) if motored else (lead, 10.0, 5.0, 20.0, 0.0, 25.0)
    first = None
    for t in tries:
        try:
            _calibrated(raw, dec, phase, (peak - t) % 360.0, u, grid, vol, cr, pressure)
        except RecordingError as e:
            first = first or e
            continue
        return (peak - t) % 360.0, t
    assert first is not None
    raise first


def _calibrated(raw, dec, phase, tdc, u, grid, vol, cr, pressure):
    """The cycles on the grid for TDC at wheel angle `tdc`, the transducer fitted on them, and
    their pressure (Pa)."""
    cyc = _on_grid(raw, dec, phase, tdc, u, grid)
    tc = analysis.calibrate_transducer(cyc.values, grid, vol, compression_ratio=cr)
    if not bool(tc.ok):
        raise RecordingError(
            raw.path,
            "transducer calibration failed: " + analysis.CALIBRATION_REASONS[int(tc.reason)],
            channel=pressure,
        )
    return cyc, tc, _pressure(tc, cyc.values)


def _pressure(tc, values) -> np.ndarray:
    """`tc.pressure_pa(values)` in numpy, the same numbers in the same dtype, without compiling
    it for every record length."""
    gain = np.asarray(tc.gain_pa_per_v)
    values = np.asarray(values)
    # the dtype jax computes in (float32 unless x64 is on)
    dtype = jax.dtypes.canonicalize_dtype(
        np.result_type(gain.dtype, values.dtype, np.asarray(tc.offset_v).dtype)
    )
    offset = np.asarray(tc.offset_v, dtype)[:, None]
    return (gain.astype(dtype) * (values.astype(dtype) - offset)).astype(dtype)


def _tdc_estimate(p, vol, grid, search):
    """`analysis.tdc_estimate` of the cycles padded with NaN ones to a multiple of 16:
    recordings of 6 to 16 cycles share one compiled program (a NaN cycle is flagged, not
    fitted; compiling costs more than fitting a few more cycles)."""
    n = p.shape[0]
    padded = np.concatenate([p, np.full(((-n) % 16, p.shape[1]), np.nan)])
    # a resampled peak may sit a fraction of a degree after TDC (edge timing, noise): allow 1 deg
    est = analysis.tdc_estimate(
        padded, vol, grid, search_deg=search, loss_angle_range_deg=(-1.0, 3.0)
    )
    return jax.tree.map(
        lambda x: np.asarray(x)[:n] if np.ndim(x) and np.shape(x)[0] == padded.shape[0] else x,
        est,
    )


def _pooled(est) -> tuple[float, float]:
    """The recording's TDC offset: the median over the cycles that found one (robust to a cycle
    whose heat release misleads the fit), and its standard error (1.25 x MAD / sqrt(n))."""
    d = np.asarray(est.offset_deg)[np.asarray(est.ok)]
    if d.size == 0:
        return float("nan"), float("nan")
    med = float(np.median(d))
    if d.size < 3:
        return med, float(est.mean_std_deg)
    spread = 1.4826 * float(np.median(np.abs(d - med)))
    return med, 1.25 * spread / np.sqrt(d.size)


def looks_motored(raw: RawRecording, dec, phase, pressure: str, spec: EngineSpec) -> bool:
    """Whether the pressure of `raw` shows no combustion, before TDC and gain are known.

    At the same distance from TDC the volume is the same, so a motored cycle's expansion retraces
    its compression (a little lower through heat loss), while a fired one expands burned gas at a
    higher pressure. With the cycles pegged (their polytropic zero) and centred on the compression
    peak, the median ratio of the pressure 80-120 deg after the peak to that as far before it is
    below 1.2 when motored. Nearer the peak the ratio does not tell them apart: a fired peak lies
    10-20 deg after TDC, which makes a fired cycle look symmetric about it. Weak combustion (a
    few percent of full load) reads as motored; `ImportOptions.motored` says it outright.
    """
    grid = np.arange(-360.0, 360.0, 1.0)
    cyc = _on_grid(raw, dec, phase, compression_peak_deg(phase), raw.channels[pressure], grid)
    vol = _volume(spec, grid)
    tc = analysis.calibrate_transducer(
        cyc.values, grid, vol, compression_ratio=float(spec.geometry.compression_ratio)
    )
    if not bool(tc.ok):
        return False
    p = _pressure(tc, cyc.values)
    d = np.arange(80.0, 121.0, 5.0)
    after = p[:, np.searchsorted(grid, d)]
    before = p[:, np.searchsorted(grid, -d)]
    ratio = np.nanmedian(after / np.where(before > 0, before, np.nan))
    return bool(ratio < 1.2)


def _record(raw, dec, cyc, p, vol, grid, tc) -> MeasuredResult:
    n_cyc, n = p.shape
    # padded with copies of the last cycle to a multiple of 16 (dropped again): records of 6 to
    # 16 cycles share one compiled program for the peak and the IMEP
    padded = np.pad(p, ((0, (-n_cyc) % 16), (0, 0)), mode="edge")
    pmax, pdeg = (np.asarray(x)[:n_cyc] for x in analysis.peak_pressure(padded, grid))
    imep = np.asarray(analysis.imep(padded, vol))[:n_cyc]
    t = np.asarray(cyc.time_s)
    step = float(grid[1] - grid[0])
    # a cycle lasts from its first grid point to the next cycle's: the last sample's own step
    duration = (t[:, -1] - t[:, 0]) + np.deg2rad(step) / np.asarray(cyc.omega)[:, -1]
    known = dec.tooth_index >= 0
    t_teeth = dec.time_s[known]
    return MeasuredResult(
        crank_angle_deg=np.asarray(grid, np.float64),
        pressure=p[:, None, :],
        pressure_voltage=np.asarray(cyc.values)[:, None, :],
        omega=np.asarray(cyc.omega),
        volume=vol[None, :],
        time=t - t[:, :1],
        cycle_start_s=t[:, 0],
        cycle_duration_s=duration,
        mean_speed_rpm=720.0 / 6.0 / duration,
        imep_pa=imep[:, None],
        pmax_pa=np.asarray(pmax)[:, None],
        pmax_deg=np.asarray(pdeg)[:, None],
        cycle_valid=np.asarray(tc.cycle_ok, bool) & np.all(np.isfinite(p), axis=-1),
        cylinder_phase_deg=np.zeros(1),
        tooth_time_s=t_teeth,
        tooth_angle_deg=np.asarray(dec.angle_deg)[known],
    )
