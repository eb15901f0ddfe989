"""The MFB50 virtual sensor of paper 002: crank speed -> synthetic torque -> LOLIMOT -> MA14.

Input vector per cycle and cylinder (eq. 8): the 13 synthetic-torque samples at 6 deg over
-36..36 deg after its firing TDC, the cycle-mean speed (rpm) and the intake pressure (bar), each
mapped to [-1, 1] inside the model. Cycles the shared misfire filter
(`estimators.segment_time_misfire`) flags are not estimated (NaN); a 14-cycle trailing moving
average follows (Pipitone's minimum number of cycles, paper 002).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from estimators.mfb50.lolimot import Lolimot
from estimators.mfb50.torque import WINDOW_DEG, synthetic_torque


SENSORS = ("encoder", "wheel")
"""'encoder': the paper's 1 deg optical encoder on the crank's free end (`spec.crank.encoder_mass`);
'wheel': a 60-2 wheel on the flywheel (`spec.crank.sensor_mass`), read by an ECU timer."""

INPUT_NAMES = tuple(f"tsynth_{int(a):+d}deg" for a in WINDOW_DEG) + (
    "mean_speed_rpm",
    "intake_pressure_bar",
)
SPEED_INPUT_NAMES = INPUT_NAMES[:-1]
"""The inputs of a sensor that reads the crank speed alone (`MFB50Sensor.speed_only`): imported
records, whose intake pressure is not measured."""


def moving_average_nan(values, n: int = 14, axis: int = 0):
    """Trailing n-cycle mean along `axis`, skipping NaNs (cycles the misfire filter removed);
    NaN where the window holds no value. The first n-1 cycles average what there is."""
    x = np.moveaxis(np.asarray(values, dtype=np.float64), axis, 0)
    ok = np.isfinite(x)
    s = np.cumsum(np.where(ok, x, 0.0), axis=0)
    c = np.cumsum(ok, axis=0).astype(np.float64)
    s = np.concatenate([np.zeros_like(s[:1]), s])
    c = np.concatenate([np.zeros_like(c[:1]), c])
    k = np.arange(1, x.shape[0] + 1)
    lo = np.maximum(k - n, 0)
    tot = s[k] - s[lo]
    cnt = c[k] - c[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)
    return np.moveaxis(out, 0, axis)


def lolimot_inputs(windows, omega, intake_pressure_bar, *, torque_per_bar: bool = False):
    """The paper's input vectors [C, n_cyl, 15]: synthetic torque windows [C, n_cyl, 13] (N m),
    cycle-mean speed of `omega` [C, S] (rad/s -> rpm), intake pressure (bar, scalar or [C]).

    `torque_per_bar=True` divides the 13 torque samples by the intake pressure (N m / bar): the
    same 15 inputs, scaled so that the gas torque, which grows with the trapped mass, comes to
    one scale over the load range (a local linear model cannot divide; measured on the protocol
    it takes the MA14 error from 0.61-1.1 deg to 0.43-0.57 deg). MFB50 depends on the shape of
    the pressure rise, not its size.

    !!! example
        ```python
        import jaxengine as je, estimators
        from jaxengine.sensors import synthetic_result
        omega = synthetic_result(speed_rpm=2000.0, ripple=0.02, n_cycles=6).omega  # [C, 720] rad/s
        ts = estimators.synthetic_torque(je.presets.get("dmb-i4"), omega)
        x = estimators.lolimot_inputs(ts.windows, omega, 0.7, torque_per_bar=True)  # [C, 4, 15]
        ```
    """
    w = np.asarray(windows, dtype=np.float64)
    n_cyc, n_cyl, _ = w.shape
    rpm = np.mean(np.asarray(omega, dtype=np.float64), axis=-1) * 30.0 / np.pi
    p = np.broadcast_to(np.asarray(intake_pressure_bar, dtype=np.float64), (n_cyc,))
    if torque_per_bar:
        if np.any(~(p > 0)):
            raise ValueError(
                "lolimot_inputs: intake_pressure_bar must be > 0 with "
                f"torque_per_bar=True, got {np.unique(p)[:5]}"
            )
        w = w / p[:, None, None]
    extra = np.broadcast_to(np.stack([rpm, p], -1)[:, None, :], (n_cyc, n_cyl, 2))
    return np.concatenate([w, extra], axis=-1)


class MFB50Estimate(eqx.Module):
    """What the sensor returns, per cycle and cylinder [C, n_cyl] (cylinders in `cylinders`).

    - `mfb50_deg`: raw per-cycle estimate (deg after firing TDC); NaN where filtered.
    - `mfb50_ma_deg`: its trailing 14-cycle moving average.
    - `misfire`: cycles the misfire filter removed.
    - `out_of_region`: cycles outside the training region (estimate given, but not trusted).
    """

    mfb50_deg: Float[Array, "cycles cyl"]
    mfb50_ma_deg: Float[Array, "cycles cyl"]
    misfire: Bool[Array, "cycles cyl"]
    out_of_region: Bool[Array, "cycles cyl"]


class MFB50Sensor(eqx.Module):
    """The MFB50 virtual sensor: an identified crank spec, a LOLIMOT model and its set-up.

    Calling it on one operating point's measured speed `omega` [C, S] (rad/s, uniform grid of
    cylinder 1's axis, e.g. `estimators.crank_speed`) and intake pressure (bar) returns an
    `MFB50Estimate`. `misfire` [C, n_cyl] (from `estimators.segment_time_misfire`) removes
    cycles; without it, the filter runs on `omega`.

    **Fields:** `model` (`Lolimot`), `spec` (the crank spec for the synthetic torque), `sensor`
    ("encoder" or "wheel"), `variant` ("flexible" or "rigid"), `cutoff_order`, `cylinders`
    (indices estimated: (0,) for the encoder case, all for the wheel), `average_cycles` (14),
    `torque_per_bar` (the torque inputs divided by the intake pressure, `lolimot_inputs`),
    `misfire_min_threshold` (the misfire filter's floor learnt in training,
    `estimators.misfire.calibrate`; 0: none), `speed_only` (no intake-pressure input: the 14
    `SPEED_INPUT_NAMES`, for records without it; the intake pressure given is ignored).

    !!! example
        ```python
        import numpy as np, fit
        spec = je.presets.get("dmb-i4")
        xs = x[np.isfinite(x).all(-1)]            # a real sensor trains on a whole map, with
        model, _ = fit.lolimot(xs, 10.0 + xs[:, 6], n_models=2,  # the bench MFB50 as labels
                               input_range=(xs.min(0) - 1.0, xs.max(0) + 1.0))
        sensor = estimators.MFB50Sensor(model, spec, sensor="wheel", cylinders=(0, 1, 2, 3),
                                        torque_per_bar=True)
        est = sensor(omega, 0.7)          # est.mfb50_deg, est.mfb50_ma_deg  [C, 4]
        ```
    """

    model: Lolimot
    spec: object
    sensor: str = eqx.field(static=True, default="wheel")
    variant: str = eqx.field(static=True, default="flexible")
    cutoff_order: float = eqx.field(static=True, default=5.0)  # the protocol's (validated)
    cylinders: tuple[int, ...] = eqx.field(static=True, default=(0, 1, 2, 3))
    average_cycles: int = eqx.field(static=True, default=14)
    torque_per_bar: bool = eqx.field(static=True, default=False)
    misfire_min_threshold: float = eqx.field(static=True, default=0.0)
    speed_only: bool = eqx.field(static=True, default=False)

    @property
    def sensor_mass(self) -> int:
        c = self.spec.crank
        return c.encoder_mass if self.sensor == "encoder" else c.sensor_mass

    def inputs(self, omega, intake_pressure_bar):
        """Input vectors [C, len(cylinders), 15] of one operating point (14: `speed_only`)."""
        ts = synthetic_torque(
            self.spec,
            omega,
            sensor_mass=self.sensor_mass,
            variant=self.variant,
            cutoff_order=self.cutoff_order,
        )
        if self.speed_only:  # NaN: the torque is not scaled and the column is dropped
            intake_pressure_bar = np.nan
        x = lolimot_inputs(
            ts.windows, omega, intake_pressure_bar, torque_per_bar=self.torque_per_bar
        )
        x = x[..., :-1] if self.speed_only else x
        return x[:, list(self.cylinders)]

    def __call__(self, omega, intake_pressure_bar, misfire=None) -> MFB50Estimate:
        from estimators.misfire.segment_time import segment_time_misfire

        x = self.inputs(omega, intake_pressure_bar)
        if misfire is None:
            det = segment_time_misfire(
                jnp.asarray(omega), self.spec, min_threshold=self.misfire_min_threshold
            )
            misfire = np.asarray(det.misfire)
        mis = np.asarray(misfire, dtype=bool)[:, list(self.cylinders)]
        ok = np.all(np.isfinite(x), axis=-1) & ~mis
        y = np.full(x.shape[:2], np.nan)
        far = np.zeros(x.shape[:2], dtype=bool)
        if ok.any():
            y[ok] = np.asarray(self.model(x[ok]))
            far[ok] = np.asarray(self.model.out_of_region(x[ok]))
        ma = moving_average_nan(y, self.average_cycles, axis=0)
        return MFB50Estimate(
            mfb50_deg=jnp.asarray(y),
            mfb50_ma_deg=jnp.asarray(ma),
            misfire=jnp.asarray(mis),
            out_of_region=jnp.asarray(far),
        )
