"""A TDNN's records from imported real recordings (`je.io.MeasuredResult`), and its prediction
put back on each cycle's crank-angle grid.

The network maps the crank speed in time to the pressure in time. A measured record has its
tooth edge times (the speed) and its calibrated pressure on a crank-angle grid with each sample's
time; the pressure is interpolated onto the network's time grid over the valid cycles, and a
record is split where an invalid cycle leaves a gap. The speed is the import's: its tooth
angles carry the wheel's tooth errors learnt on import, so the teeth beside the gap do not
spike.

A `reference` cycle (the map's mean cycle of the operating point, `estimators.baselines`) makes
the network learn and predict the deviation from it: the map gives the mean, the network what
this cycle does differently.
"""

import numpy as np

import jaxengine as je

from .network import TDNN
from .time_input import uniform_speed


def measured_speed(
    result,
    *,
    pattern: str = "60-2",
    rate_hz: float = 10240.0,
    decimation: int = 5,
    cycle_alpha: float = 1.0,
) -> je.sensors.UniformSignal:
    """The crank speed (rad/s) of a measured record at the network's rate, from its tooth
    edge times and (pitch-corrected, unwrapped) tooth angles."""
    t = np.asarray(result.tooth_time_s, np.float64)
    a = np.asarray(result.tooth_angle_deg, np.float64)
    # a batch pads the teeth with NaN: a cycle average would carry its speed into them
    keep = np.isfinite(t) & np.isfinite(a)
    t, a = t[keep], a[keep]
    speed = np.r_[np.nan, np.deg2rad(np.diff(a)) / np.diff(t)]
    return uniform_speed(
        t,
        speed,
        je.sensors.wheel_pattern(pattern).n_teeth,
        acquisition_rate_hz=rate_hz * decimation,
        decimation=decimation,
        cycle_alpha=cycle_alpha,
    )


def _absolute_times(result) -> np.ndarray:
    """Time (s, the recording's clock) of every grid sample, [n_cycles, n_angles]."""
    return np.asarray(result.cycle_start_s, np.float64)[:, None] + np.asarray(result.time)


def measured_records(
    result,
    *,
    cylinder: int = 0,
    pattern: str = "60-2",
    rate_hz: float = 10240.0,
    decimation: int = 5,
    cycle_alpha: float = 1.0,
    min_samples: int = 2048,
    reference=None,
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(speed x [n] rad/s, pressure y [n] Pa, start_s) at `rate_hz` from one measured record,
    one per stretch of valid cycles at least `min_samples` long.

    **Arguments:** a `je.io.MeasuredResult` (from `jaxengine import`), the cylinder with the
    transducer, the wheel `pattern`, the network rate and decimation (`estimators.TDNNConfig`),
    `cycle_alpha` (see `estimators.speed_signal`), and a `reference` cycle [n_angles] (Pa) to
    subtract (the map's mean cycle: the network then learns the deviation from it).

    !!! example
        ```python
        import os, tempfile
        import jaxengine as je
        from jaxengine.recording import import_recording, synthetic_recording
        from estimators.tdnn.measured_input import measured_records
        spec = je.presets.get("si-1cyl")
        path = os.path.join(tempfile.mkdtemp(), "fired.txt")
        synthetic_recording(spec, path, duration_s=0.4, heat_j=250.0)
        rec = import_recording(path, spec).result
        [(x.shape, y.shape) for x, y, _ in measured_records(rec)]   # one stretch
        ```
    """
    x = measured_speed(
        result, pattern=pattern, rate_hz=rate_hz, decimation=decimation, cycle_alpha=cycle_alpha
    )
    t = _absolute_times(result)
    p = np.asarray(result.pressure, np.float64)[:, cylinder]
    if reference is not None:
        p = p - np.asarray(reference, np.float64)[None, :]
    good = np.asarray(result.cycle_valid, bool) & np.all(np.isfinite(p), axis=1)
    grid_t = float(x.start_s) + np.arange(x.values.shape[-1]) / x.rate_hz
    y = np.interp(grid_t, t[good].ravel(), p[good].ravel(), left=np.nan, right=np.nan)
    for c in np.flatnonzero(~good):
        # no pressure strictly between the neighbouring cycles' samples
        after = t[c - 1, -1] if c > 0 else -np.inf
        before = t[c + 1, 0] if c + 1 < len(t) else np.inf
        y[(grid_t > after) & (grid_t < before)] = np.nan
    out = []
    finite = np.isfinite(y) & np.isfinite(np.asarray(x.values))
    edges = np.flatnonzero(np.diff(np.r_[0, finite.astype(int), 0]))
    for lo, hi in zip(edges[::2], edges[1::2], strict=True):
        if hi - lo < min_samples:
            continue
        seg_x = np.asarray(x.values)[lo:hi]
        seg_y = y[lo:hi]
        out.append((seg_x, seg_y, float(grid_t[lo])))
    return out


def predict_measured(model: TDNN, result, *, pattern: str = "60-2", reference=None) -> np.ndarray:
    """The model's pressure (Pa) on each cycle's crank-angle grid, [n_cycles, n_angles]; NaN
    where the network has no output yet (its first K samples) or past the record's end. A model
    trained with a `reference` cycle predicts the deviation from it: pass the same one.

    !!! example
        ```python
        import jax
        from estimators import TDNN
        from estimators.tdnn.measured_input import predict_measured
        # rec: the imported record of `measured_records`' example
        predict_measured(TDNN(500, key=jax.random.key(0)), rec).shape   # (cycles, angles)
        ```
    """
    x = measured_speed(
        result,
        pattern=pattern,
        rate_hz=model.rate_hz,
        decimation=model.decimation,
        cycle_alpha=model.cycle_alpha,
    )
    values = np.asarray(x.values)
    ok = np.isfinite(values)
    first = int(np.argmax(ok))
    last = len(ok) - int(np.argmax(ok[::-1]))
    values = values[first:last]
    t = _absolute_times(result)
    if len(values) < model.n_delays:
        return np.full(t.shape, np.nan)
    yhat = np.asarray(model(values))
    times = float(x.start_s) + (first + model.offset + np.arange(len(yhat))) / x.rate_hz
    p = np.interp(t, times, yhat, left=np.nan, right=np.nan)
    return p if reference is None else p + np.asarray(reference, np.float64)[None, :]
