"""The MFB50 sensor inside a spark loop: cycle by cycle, under `jax.jit`, from flywheel speed.

The loop hands over the flywheel speed of the last two cycles (`je.control.CycleSignals`);
the synthetic torque of the rigid variant (paper 002, eq. 5 corrected:
J(theta) theta'' - T_mass, `estimators.synthetic_torque`) is computed at the 13 angles -36..36 deg
around each cylinder's latest closed event only, the acceleration from a derivative-of-Gaussian
filter with its -3 dB point at `cutoff_order` (the offline sensor's FFT low-pass would cost a
1440-point transform a cycle), and fed with the cycle's speed and
manifold pressure to the LOLIMOT model. An estimate is invalid where the input lies outside the
model's region (`Lolimot.out_of_region`, which also catches the torque shape of a misfire: the
model is trained on burning cycles only) or is not finite.
The same `inputs` make the training set from simulated records (`loop_training_set`), so the
model is trained on exactly what it sees in the loop.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from estimators.mfb50.lolimot import Lolimot
from estimators.mfb50.torque import WINDOW_DEG, chain_matrices, throw_terms
from jaxengine.control import CycleSignals, Observation


class LoopMFB50Sensor(eqx.Module):
    """LOLIMOT on in-loop synthetic torque. Build with `loop_mfb50_sensor`; fields: `model`
    (`Lolimot`, None before training), `inertia` (sum of mean inertias, kg m^2), `varying` and
    `mass_term` [2 S] (the throws' varying inertia and mass-torque coefficients on the two-cycle
    grid), `firing_deg`, `step_deg`, `cutoff_order`, `torque_per_bar` (static)."""

    model: Lolimot | None
    inertia: float = eqx.field(static=True)
    varying: Float[Array, " samples2"]
    mass_term: Float[Array, " samples2"]
    firing_deg: tuple[float, ...] = eqx.field(static=True)
    step_deg: float = eqx.field(static=True)
    cutoff_order: float = eqx.field(static=True)
    torque_per_bar: bool = eqx.field(static=True)

    def kernel(self):
        """Derivative-of-Gaussian taps [2 h + 1] (per sample) for d omega / d theta: a low-pass
        whose -3 dB point is at `cutoff_order` per revolution (sigma = 0.1874 rev / order)."""
        sigma = 0.1874 * 360.0 / self.cutoff_order / self.step_deg  # samples
        half = int(np.ceil(3.0 * sigma))
        j = np.arange(-half, half + 1, dtype=np.float64)
        g = j * np.exp(-0.5 * (j / sigma) ** 2)
        return g / np.sum(j * g)  # exact on a linear ramp

    def inputs(self, omega2, speed_rpm, intake_pressure_bar, lag):
        """LOLIMOT inputs [n_cyl, 15] of each cylinder's latest closed event (`lag` [n_cyl])."""
        taps = self.kernel()
        half = taps.size // 2
        tdc = jnp.asarray(self.firing_deg) - 720.0 * lag + 1080.0
        idx = jnp.round((tdc[:, None] + jnp.asarray(WINDOW_DEG)[None, :]) / self.step_deg)
        idx = idx.astype(jnp.int32)  # [n_cyl, 13] samples of the two-cycle buffer
        around = omega2[idx[..., None] + np.arange(-half, half + 1)]  # [n_cyl, 13, taps]
        w = omega2[idx]
        # d omega / dt = omega d omega / d theta; the torque of eq. 5 at the 13 angles
        accel = w * (around @ jnp.asarray(taps)) / np.deg2rad(self.step_deg)
        windows = (self.inertia + self.varying[idx]) * accel + self.mass_term[idx] * w**2
        if self.torque_per_bar:
            windows = windows / intake_pressure_bar
        n_cyl = windows.shape[0]
        extra = jnp.broadcast_to(jnp.stack([speed_rpm, intake_pressure_bar]), (n_cyl, 2))
        return jnp.concatenate([windows, extra], axis=-1)

    def check(self, spec, output_step_deg: float) -> None:
        """A clear error when the loop's engine or grid is not the one the sensor was built for."""
        firing = tuple(float(f) for f in np.asarray(spec.geometry.firing_angles_deg))
        if not np.allclose(firing, self.firing_deg) or len(firing) != len(self.firing_deg):
            raise ValueError(
                f"LoopMFB50Sensor: built for firing angles {list(self.firing_deg)} deg, the loop's "
                f"engine has {list(firing)}; build and train it for this engine"
            )
        if abs(float(output_step_deg) - self.step_deg) > 1e-9:
            raise ValueError(
                f"LoopMFB50Sensor: built on a {self.step_deg} deg grid, the loop samples every "
                f"{output_step_deg} deg; pass output_step_deg={self.step_deg}"
            )

    def __call__(self, s: CycleSignals) -> Observation:
        if self.model is None:
            raise ValueError("LoopMFB50Sensor: no model; train one (see loop_training_set)")
        x = self.inputs(s.omega, s.speed_rpm, s.intake_pressure_bar, s.lag)
        mfb50 = self.model(x)
        valid = ~self.model.out_of_region(x) & jnp.isfinite(mfb50)
        work = jnp.sum(x[:, : len(WINDOW_DEG)], axis=-1) * np.deg2rad(WINDOW_DEG[1] - WINDOW_DEG[0])
        return Observation(
            jnp.where(valid, mfb50, 0.0), valid, work, s.speed_rpm, s.intake_pressure_bar, s.lag
        )


def loop_mfb50_sensor(
    spec,
    model: Lolimot | None = None,
    *,
    step_deg: float = 1.0,
    cutoff_order: float = 5.0,
    torque_per_bar: bool = True,
) -> LoopMFB50Sensor:
    """A `LoopMFB50Sensor` for `spec` (its crank and geometry) on the loop's output grid.

    !!! example
        ```python
        import jaxengine as je, estimators
        sensor = estimators.loop_mfb50_sensor(je.presets.get("dmb-i4"))  # then train its model
        ```
    """
    n = int(round(1440.0 / step_deg))
    theta = -1080.0 + step_deg * np.arange(n)
    firing = np.asarray(spec.geometry.firing_angles_deg, dtype=np.float64)
    own = np.mod(theta[:, None] - firing[None, :] + 360.0, 720.0) - 360.0
    ma_dx2, ma_dxddx, ma_mean = throw_terms(spec, own)
    inertia = float(np.sum(chain_matrices(spec)[0]))
    return LoopMFB50Sensor(
        model,
        inertia,
        jnp.asarray(np.sum(ma_dx2 - ma_mean, axis=1)),
        jnp.asarray(np.sum(ma_dxddx, axis=1)),
        tuple(float(f) for f in firing),
        float(step_deg),
        float(cutoff_order),
        bool(torque_per_bar),
    )


def loop_training_set(sensor: LoopMFB50Sensor, res, intake_pressure_bar, window_end_deg=130.0):
    """(x [N, 15], y [N]) from simulated records `res` (a batch [B, C, ...] or one record):
    each pair of consecutive cycles gives each cylinder's latest closed event, labelled with
    its true MFB50 (misfires and NaN labels dropped). `intake_pressure_bar`: [B] or scalar.

    !!! example
        ```python
        import jax, jaxengine as je, estimators
        spec = je.presets.get("dmb-i4")
        res = je.simulate(spec, je.OperatingPoint(intake_pressure_bar=0.6), n_cycles=3,
                          key=jax.random.key(0), step_deg=1.0)
        x, y = estimators.loop_training_set(estimators.loop_mfb50_sensor(spec), res, 0.6)
        x.shape[1]   # 15
        ```
    """
    omega = np.asarray(res.omega)
    mfb50 = np.asarray(res.mfb50_deg)
    if omega.ndim == 2:
        omega, mfb50 = omega[None], mfb50[None]
    p = np.broadcast_to(np.asarray(intake_pressure_bar, dtype=np.float64), omega.shape[:1])
    firing = np.asarray(sensor.firing_deg)
    lag = (firing + window_end_deg > 360.0 - sensor.step_deg).astype(np.int32)
    pairs = np.concatenate([omega[:, :-1], omega[:, 1:]], axis=-1)  # [B, C-1, 2S]
    duration = np.asarray(res.cycle_duration_s).reshape(omega.shape[:2])
    rpm = 120.0 / duration[:, 1:]  # as the loop reads it: 720 deg over the cycle's duration
    f = jax.jit(
        jax.vmap(jax.vmap(sensor.inputs, in_axes=(0, 0, None, None)), in_axes=(0, 0, 0, None))
    )
    x = np.asarray(f(jnp.asarray(pairs), jnp.asarray(rpm), jnp.asarray(p), jnp.asarray(lag)))
    k = np.arange(1, omega.shape[1])[:, None] - lag[None, :]  # event of each pair and cylinder
    y = mfb50[:, k, np.arange(firing.size)[None, :]]  # [B, C-1, n_cyl]
    x, y = x.reshape(-1, x.shape[-1]), y.reshape(-1)
    ok = np.isfinite(y) & np.all(np.isfinite(x), axis=-1)
    return x[ok], y[ok]


LOOP_INPUTS = "loop-rigid-two-cycles"
"""The `meta["inputs"]` mark of an in-loop sensor file: its model reads `LoopMFB50Sensor.inputs`,
not the offline sensor's (`MFB50Sensor.inputs`); each refuses the other's files."""


def save_loop_mfb50(path, sensor: LoopMFB50Sensor, spec) -> None:
    """Write an in-loop sensor (its LOLIMOT model and set-up, `spec` for the engine) as an
    MFB50 sensor file (`estimators.save_mfb50`) marked for in-loop inputs.

    !!! example
        ```python
        import numpy as np, jaxengine as je, estimators, fit
        spec = je.presets.get("dmb-i4")
        x = np.random.default_rng(0).uniform(-1, 1, (200, 15))
        model, _ = fit.lolimot(x, 10.0 + x[:, 6], n_models=2)
        estimators.save_loop_mfb50("loop.eqx", estimators.loop_mfb50_sensor(spec, model), spec)
        sensor = estimators.load_loop_mfb50("loop.eqx", spec)
        ```
    """
    from estimators.mfb50.model_file import save_mfb50
    from estimators.mfb50.sensor import MFB50Sensor

    if sensor.model is None:
        raise ValueError("save_loop_mfb50: the sensor has no model yet")
    offline = MFB50Sensor(
        sensor.model,
        spec,
        sensor="wheel",
        variant="rigid",
        cutoff_order=sensor.cutoff_order,
        torque_per_bar=sensor.torque_per_bar,
    )
    save_mfb50(path, offline, meta={"inputs": LOOP_INPUTS, "step_deg": sensor.step_deg})


def load_loop_mfb50(path, spec, *, step_deg: float | None = None) -> LoopMFB50Sensor:
    """Read a file of `save_loop_mfb50` as a `LoopMFB50Sensor` for `spec` (same engine layout:
    cylinders and firing angles, else an error naming the mismatch)."""
    from estimators.mfb50.model_file import load_mfb50, read_header

    header = read_header(path)
    meta = header.get("meta") or {}
    if meta.get("inputs") != LOOP_INPUTS:
        raise ValueError(
            f"{path}: an offline MFB50 sensor (jaxengine train lolimot); the loop needs one "
            "trained on in-loop inputs (estimators.loop_training_set, save_loop_mfb50)"
        )
    saved = load_mfb50(path)
    ours = np.asarray(spec.geometry.firing_angles_deg, dtype=np.float64)
    theirs = np.asarray(saved.spec.geometry.firing_angles_deg, dtype=np.float64)
    if ours.shape != theirs.shape or not np.allclose(ours, theirs):
        raise ValueError(
            f"{path}: trained for firing angles {theirs.tolist()} deg, the engine has "
            f"{ours.tolist()}; train the sensor for this engine"
        )
    step = float(meta.get("step_deg", 1.0)) if step_deg is None else float(step_deg)
    if abs(step - float(meta.get("step_deg", 1.0))) > 1e-9:
        raise ValueError(
            f"{path}: trained on a {meta.get('step_deg')} deg grid, asked for {step} deg; "
            "run the loop with --step at the training grid"
        )
    return loop_mfb50_sensor(
        saved.spec,
        saved.model,
        step_deg=step,
        cutoff_order=saved.cutoff_order,
        torque_per_bar=saved.torque_per_bar,
    )
