"""What the MFB50 sensor needs from an imported real record (`je.io.MeasuredResult`): the wheel's
crank speed on the sensor's 1 deg grid, the shared misfire filter's flags, and the labels (R&W
MFB50 of the calibrated measured pressure).

A record has no measured intake pressure: the sensor reads the speed alone
(`MFB50Sensor.speed_only`). On a single-cylinder engine the flywheel speed carries that cylinder's
gas torque without the other cylinders' overlap, which is what the synthetic torque inverts.
"""

import jax.numpy as jnp
import numpy as np

from jaxengine import analysis

from .model_file import SPEED_GRID_DEG


def speed_on_grid(result) -> np.ndarray:
    """The record's crank speed (rad/s) [n_cycles, 720] on the sensor's 1 deg grid of cylinder 1's
    axis (-360..359 deg), linear between the record's grid points; NaN for invalid cycles."""
    theta = np.asarray(result.crank_angle_deg, np.float64)
    omega = np.asarray(result.omega, np.float64)
    grid = -360.0 + SPEED_GRID_DEG * np.arange(int(round(720.0 / SPEED_GRID_DEG)))
    out = np.stack([np.interp(grid, theta, w, left=np.nan, right=np.nan) for w in omega])
    if theta[-1] < grid[-1]:  # the last degrees come from the next cycle's start
        nxt = np.r_[omega[1:, 0], np.nan]
        late = grid > theta[-1]
        frac = (grid[late] - theta[-1]) / (theta[0] + 720.0 - theta[-1])
        out[:, late] = omega[:, -1:] + frac[None, :] * (nxt[:, None] - omega[:, -1:])
    out[~np.asarray(result.cycle_valid, bool)] = np.nan
    return out


def filled_speed(result) -> np.ndarray:
    """`speed_on_grid` with each invalid cycle at the record's mean speed: the synthetic torque
    and the misfire filter run over whole records (those cycles are labelled and scored NaN)."""
    omega = speed_on_grid(result)
    mean = np.nanmean(omega) if np.isfinite(omega).any() else 1.0
    return np.where(np.isfinite(omega), omega, mean)


def record_arrays(result, spec, *, misfire_min_threshold: float = 0.0) -> dict:
    """The MFB50 sensor's arrays of one imported record (the keys of `dataset_arrays`, one
    operating point): `omega` [C, 720] (rad/s, `filled_speed`), `misfire` [C, n_cyl] (the
    shared filter), `misfire_excess`, `label` (R&W MFB50 of the measured pressure, deg; NaN for
    a misfire or an invalid cycle) and `misfire_true` (R&W finds no combustion) [C, n_cyl].

    !!! example
        ```python
        import numpy as np, jaxengine as je
        from estimators.mfb50.measured import record_arrays
        theta = np.arange(-360.0, 360.0, 1.0)
        rec = je.io.MeasuredResult.empty(n_cycles=2, n_cyl=1, crank_angle_deg=theta, n_teeth=4)
        record_arrays(rec, je.presets.get("si-1cyl"))["label"].shape   # (2, 1): NaN, invalid
        ```
    """
    from estimators.misfire.calibrate import misfire_excess
    from estimators.misfire.segment_time import segment_time_misfire

    omega = filled_speed(result)
    n_cycles = omega.shape[0]
    signal = jnp.asarray(omega)
    det = segment_time_misfire(signal, spec, min_threshold=misfire_min_threshold)
    theta = np.asarray(result.crank_angle_deg, np.float64)
    p = np.asarray(result.pressure, np.float64)  # [C, n_cyl, S]
    vol = np.asarray(result.volume, np.float64)
    label = np.full(p.shape[:2], np.nan)
    fired = np.zeros(p.shape[:2], bool)
    scored = np.zeros(p.shape[:2], bool)
    valid = np.asarray(result.cycle_valid, bool)
    for c in range(p.shape[1]):
        ok = valid & np.all(np.isfinite(p[:, c]), axis=1)
        scored[:, c] = ok
        if ok.any():
            rw = analysis.rassweiler_whitrow(p[ok, c], vol[c], theta)
            fired[ok, c] = ~np.asarray(rw.misfire)
            label[ok, c] = np.where(fired[ok, c], np.asarray(rw.mfb50_deg), np.nan)
    misfire = np.array(det.misfire, bool)
    misfire[~valid] = False
    return dict(
        omega=omega,
        misfire=misfire,
        misfire_excess=np.asarray(misfire_excess(signal, spec)),
        label=label,
        truth=label,
        misfire_true=scored & ~fired,
        n_cycles=n_cycles,
    )
