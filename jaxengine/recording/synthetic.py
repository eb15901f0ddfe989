"""A raw bench recording with a known answer: wheel and transducer voltages of a synthetic engine.

What a bench writes (time, wheel-sensor voltage, pressure-transducer voltage) for a
single-cylinder engine whose TDC angle, transducer gain and offsets are known, so the import
can be checked against the truth without real data.
"""

import gzip
import os

import numpy as np

from jaxengine.analysis import synthetic_cycle
from jaxengine.sensors import wheel_pattern
from jaxengine.simulator.spec import EngineSpec


def spec_cycle(spec: EngineSpec, heat_j: float, speed_rpm: float) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic fired cycle of `spec`'s geometry (`jaxengine.analysis.synthetic_cycle`,
    0.95 bar at IVC) on a 0.1-deg grid: (crank angle deg from firing TDC, pressure Pa).

    !!! example
        ```python
        import jaxengine as je
        from jaxengine.recording.synthetic import spec_cycle
        angle, pressure = spec_cycle(je.presets.get("si-1cyl"), heat_j=300.0, speed_rpm=1500.0)
        angle.shape        # (7200,)
        ```
    """
    g = spec.geometry
    fine = np.arange(-360.0, 360.0, 0.1)
    tr = synthetic_cycle(
        fine,
        bore=float(g.bore),
        stroke=float(g.stroke),
        conrod=float(g.conrod),
        compression_ratio=float(g.compression_ratio),
        pin_offset=float(g.pin_offset),
        heat_j=heat_j,
        speed_rpm=speed_rpm,
        p_ivc_pa=0.95e5,
    )
    return fine, np.asarray(tr["pressure"])


def synthetic_recording(
    spec: EngineSpec,
    path: str | os.PathLike | None = None,
    *,
    speed_rpm: float = 3000.0,
    duration_s: float = 0.5,
    rate_hz: float = 100e3,
    wheel: str = "60-2",
    tdc_wheel_deg: float = 84.0,
    gain_pa_per_v: float = 2.6e6,
    offset_v: float = 1.5,
    offset_drift_v_per_s: float = 0.2,
    heat_j: float = 250.0,
    ripple: float = 0.05,
    noise_v: float = 2e-3,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Samples of a fired (or, with `heat_j=0`, motored) single-cylinder recording, written as a
    tab-separated text file (`.gz` compressed by the suffix) without header when `path` is given.

    **Arguments:** the engine `spec` (its geometry), speed (rev/min) with a once-per-cycle
    `ripple` (fraction), length (s) and rate (Hz), the wheel pattern and the wheel angle of
    firing TDC after tooth 0 (deg), the transducer's gain (Pa/V) and offset (V) drifting by
    `offset_drift_v_per_s`, the heat released per cycle (J), voltage noise (V) and a seed.

    **Returns:** `{"time_s", "wheel_v", "pressure_v", "pressure_pa", "crank_angle_deg"}` [n]
    (the crank angle continuous, firing TDC at 0 + 720 k).

    !!! example
        ```python
        import jaxengine as je
        from jaxengine.recording import synthetic_recording
        rec = synthetic_recording(je.presets.get("si-1cyl"), duration_s=0.1)
        rec["wheel_v"].shape        # (10000,)
        ```
    """
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration_s * rate_hz))) / rate_hz
    w = 6.0 * speed_rpm  # deg/s
    period = 720.0 / w
    # crank angle: uniform speed with a once-per-cycle ripple, starting 100 deg before a TDC
    theta = -100.0 + w * t - ripple * w * period / (2 * np.pi) * np.sin(2 * np.pi * t / period)
    fine, fine_pressure = spec_cycle(spec, heat_j, speed_rpm)
    cycle_angle = (theta + 360.0) % 720.0 - 360.0
    p = np.interp(cycle_angle, fine, fine_pressure)
    pat = wheel_pattern(wheel)
    pitch = float(pat.pitch_deg)
    positions = int(round(360.0 / pitch))
    # tooth k's edge at its nominal angle; the teeth missing from the gap before tooth 0 are low
    present = np.ones(positions, bool)
    present[positions - int(pat.gap_before[0]) :] = False
    phi = (theta + tdc_wheel_deg) % 360.0
    pos = np.floor(phi / pitch).astype(int) % positions
    # a Hall sensor's flanks take a finite angle (here a tenth of the pitch), so edge times are
    # found between samples rather than quantised to them
    within = phi % pitch
    ramp = 0.1 * pitch
    level = np.minimum(np.clip(within / ramp, 0, 1), np.clip((0.5 * pitch - within) / ramp, 0, 1))
    level = np.where(present[pos], level, 0.0)
    wheel_v = -0.8 + 5.3 * level + noise_v * rng.standard_normal(t.size)
    offset = offset_v + offset_drift_v_per_s * t
    pressure_v = offset + p / gain_pa_per_v + noise_v * rng.standard_normal(t.size)
    out = {
        "time_s": t,
        "wheel_v": wheel_v,
        "pressure_v": pressure_v,
        "pressure_pa": p,
        "crank_angle_deg": theta,
    }
    if path is not None:
        path = os.fspath(path)
        table = np.c_[t, wheel_v, pressure_v]
        opener = gzip.open if path.endswith(".gz") else open
        with opener(path, "wt") as fh:
            np.savetxt(fh, table, delimiter="\t", fmt=["%.6f", "%.5f", "%.5f"])
    return out
