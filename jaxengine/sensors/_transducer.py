"""Piezoelectric cylinder-pressure transducer: gain, offset, noise, thermal shock, knock."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._interp import cycle_normal, cycle_uniform
from ._resample import (
    UniformSignal,
    from_cylinder1_axis,
    grid_to_time,
    sample_plan,
    scatter_samples,
    to_cylinder1_axis,
)
from ._toothed_wheel import _res_fields, times_at_angles


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


class PressureTransducer(eqx.Module):
    """A piezoelectric pressure transducer with its charge amplifier.

    measured = gain * (p + thermal_shock_error) + offset + knock + noise, where

    - `gain`: sensitivity ratio measured / true (1 = calibrated).
    - `offset_pa`, `offset_std_pa`: constant offset and the std of a random offset drawn per cycle
      (Pa); a piezo sensor reads pressure changes, so the absolute level must be pegged.
    - `noise_pa`: std of white noise per sample (Pa).
    - `thermal_shock_pa`, `thermal_shock_tau_s`, `wall_temperature_k`: thermal-shock drift: the
      diaphragm heats with the burned gas and reads low: error = -thermal_shock_pa * y, with y the
      first-order lag (time constant tau) of (T_gas - T_wall) / 1000 K.
    - `knock_amplitude_pa`, `knock_frequency_hz`, `knock_decay_s`, `knock_onset_deg`,
      `knock_probability`: an optional knock oscillation A exp(-s/decay) sin(2 pi f s), s the time
      since the onset angle (deg after each cylinder's firing TDC), in a random share of cycles.

    !!! example
        ```python
        import jaxengine as je
        tr = je.sensors.PressureTransducer(gain=1.02, offset_pa=0.4e5, noise_pa=2e3,
                                           thermal_shock_pa=0.3e5, knock_amplitude_pa=2e5)
        ```
    """

    gain: Float[Array, ""] = eqx.field(converter=_f, default=1.0)
    offset_pa: Float[Array, ""] = eqx.field(converter=_f, default=0.0)
    offset_std_pa: Float[Array, ""] = eqx.field(converter=_f, default=0.0)
    noise_pa: Float[Array, ""] = eqx.field(converter=_f, default=0.0)
    thermal_shock_pa: Float[Array, ""] = eqx.field(converter=_f, default=0.0)
    thermal_shock_tau_s: Float[Array, ""] = eqx.field(converter=_f, default=5e-3)
    wall_temperature_k: Float[Array, ""] = eqx.field(converter=_f, default=450.0)
    knock_amplitude_pa: Float[Array, ""] = eqx.field(converter=_f, default=0.0)
    knock_frequency_hz: Float[Array, ""] = eqx.field(converter=_f, default=6000.0)
    knock_decay_s: Float[Array, ""] = eqx.field(converter=_f, default=1e-3)
    knock_onset_deg: Float[Array, ""] = eqx.field(converter=_f, default=10.0)
    knock_probability: Float[Array, ""] = eqx.field(converter=_f, default=1.0)


class AngleSignal(eqx.Module):
    """Samples per crank angle, each cylinder on its own axis.

    - `values`: [C, N_cyl, L] (signal units, Pa for pressure).
    - `angle_deg`: [L] sample angles (deg after each cylinder's firing TDC).
    """

    values: Float[Array, "cycles cyl samples"] = eqx.field(converter=jnp.asarray)
    angle_deg: Float[Array, " samples"] = eqx.field(converter=jnp.asarray)


def _thermal_shock_state(temp1, time, dur, tr):
    """First-order lag of (T - T_wall)/1000 K along the record, on cylinder 1's axis [C, N, S].

    y_n = a_n y_{n-1} + (1 - a_n) u_n, a_n = exp(-dt_n / tau) (exact for u held over each step),
    started at the first cycle's mean (a sensor already warm). Two short scans instead of one
    over the record: within every cycle at once from y = 0 (its response is A y_in + B), then the
    cycle-start states across cycles.
    """
    n_cyc, n_cyl, n_s = temp1.shape
    u = jnp.maximum(temp1 - tr.wall_temperature_k, 0.0) / 1000.0  # [C, N, S]
    prev_end = jnp.concatenate([time[:1, :1], (time[:-1, -1] - dur[:-1])[:, None]], 0)
    dt = jnp.diff(jnp.concatenate([prev_end, time], 1), axis=1)  # [C, S]
    a = jnp.exp(-dt / tr.thermal_shock_tau_s)

    def within(carry, x):
        big_a, big_b = carry
        a_s, u_s = x  # [C], [C, N]
        big_a = a_s * big_a
        big_b = a_s[:, None] * big_b + (1.0 - a_s)[:, None] * u_s
        return (big_a, big_b), (big_a, big_b)

    init = (jnp.ones(n_cyc, u.dtype), jnp.zeros((n_cyc, n_cyl), u.dtype))
    _, (big_a, big_b) = jax.lax.scan(within, init, (a.T, jnp.moveaxis(u, 2, 0)))
    # big_a [S, C], big_b [S, C, N]: y[c, s] = big_a[s, c] y_in[c] + big_b[s, c]

    def across(y_in, x):
        a_end, b_end = x
        return a_end * y_in + b_end, y_in

    y0 = jnp.mean(u[0], axis=-1)  # [N]
    _, y_in = jax.lax.scan(across, y0, (big_a[-1], big_b[-1]))  # [C, N]
    y = big_a[:, :, None] * y_in[None] + big_b  # [S, C, N]
    return jnp.moveaxis(y, 0, 2)


def _knock(tau, onset, amp, tr):
    """Knock oscillation at times `tau` [C, K] from the cycle start; onset, amp [C, N]."""
    s = tau[:, None, :] - onset[:, :, None]
    osc = jnp.exp(-jnp.maximum(s, 0.0) / tr.knock_decay_s) * jnp.sin(
        2.0 * jnp.pi * tr.knock_frequency_hz * s
    )
    return jnp.where(s >= 0.0, amp[:, :, None] * osc, 0.0)


def _active(x) -> bool:
    """Whether an effect is on: False only for a concrete zero (then its work is skipped)."""
    return isinstance(x, jax.core.Tracer) or bool(np.any(np.asarray(x) != 0))


def _clean_on_grid(fields, pressure, temperature, phase, tr, key_off, key_knock, on):
    a, time, w, dur = fields
    n_cyc, n_cyl, n_s = pressure.shape
    step = 720.0 / n_s
    p1 = to_cylinder1_axis(pressure, phase, step)
    meas = tr.gain * p1
    if on["shock"]:
        t1 = to_cylinder1_axis(temperature, phase, step)
        meas = meas - tr.gain * tr.thermal_shock_pa * _thermal_shock_state(t1, time, dur, tr)
    off = jnp.broadcast_to(tr.offset_pa, (n_cyc, n_cyl))
    if on["offset_std"]:
        off = off + tr.offset_std_pa * cycle_normal(key_off, n_cyc, (n_cyl,), p1.dtype)
    meas = meas + off[:, :, None]
    if not on["knock"]:
        return meas, None, None
    # Knock onset on cylinder 1's axis, timed on the sensor mass's angle-time relation.
    on1 = (tr.knock_onset_deg + phase + 360.0) % 720.0 - 360.0  # [N]
    onset, _ = times_at_angles(a, time, w, dur, on1)  # [C, N]
    hit = cycle_uniform(key_knock, n_cyc, (n_cyl,), p1.dtype) < tr.knock_probability
    amp = tr.knock_amplitude_pa * hit.astype(p1.dtype)
    return meas, onset, amp


@eqx.filter_jit
def _per_angle(fields, pressure, temperature, phase, tr, key, stride, on):
    k_off, k_knock, k_noise = jax.random.split(key, 3)
    meas, onset, amp = _clean_on_grid(fields, pressure, temperature, phase, tr, k_off, k_knock, on)
    step = 720.0 / pressure.shape[-1]
    if on["knock"]:
        meas = meas + _knock(fields[1], onset, amp, tr)  # at the grid times, cylinder 1's axis
    own = from_cylinder1_axis(meas, phase, step)[..., ::stride]
    if on["noise"]:
        own = own + tr.noise_pa * cycle_normal(k_noise, own.shape[0], own.shape[1:], own.dtype)
    return own


@eqx.filter_jit
def _in_time(fields, pressure, temperature, phase, tr, key, first, tau, valid, n, on):
    k_off, k_knock, k_noise = jax.random.split(key, 3)
    meas, onset, amp = _clean_on_grid(fields, pressure, temperature, phase, tr, k_off, k_knock, on)
    vals = grid_to_time(fields[1], fields[3], meas, first, tau, valid, n)  # [N, n]
    if not (on["knock"] or on["noise"]):
        return vals
    extra = jnp.zeros((tau.shape[0], pressure.shape[1], tau.shape[1]), vals.dtype)  # [C, N, K]
    if on["knock"]:
        extra = extra + _knock(tau, onset, amp, tr)
    if on["noise"]:
        extra = extra + tr.noise_pa * cycle_normal(
            k_noise, extra.shape[0], extra.shape[1:], vals.dtype
        )
    return vals + scatter_samples(jnp.moveaxis(extra, 1, 0), first, valid, n)


def pressure_transducer(
    res,
    transducer: PressureTransducer | None = None,
    *,
    key,
    rate_hz: float | None = None,
    n_samples: int | None = None,
    resolution_deg: float | None = None,
    samples_per_cycle: int | None = None,
):
    """What an indicating system records from each cylinder's pressure transducer.

    **Arguments:**
    - `res`: result with `pressure` [C, N, S] (Pa, own axes), `time`, `cycle_duration_s`,
      `cylinder_phase_deg`, `sensor_angle_deg`, `omega`, and `temperature` [C, N, S] (K) when the
      thermal shock is on.
    - `transducer`: a [`jaxengine.sensors.PressureTransducer`][] (default: ideal).
    - `key`: a `jax.random.key` for offsets, knock occurrence and noise; cycle c draws from
      fold_in(key, c), so draws do not depend on the number of cycles (vmap with one key per op).
    - `rate_hz`: sample in time at this rate (Hz, e.g. 51200.0); None samples per crank angle.
    - `n_samples`: number of time samples from t = 0 (static; default the whole record).
    - `samples_per_cycle`: time mode under jit/vmap: see [`jaxengine.sensors.resample_to_time`][].
    - `resolution_deg`: angle-mode sample step (deg), a multiple of the result's output step
      (finer sampling needs a finer `output_step_deg` in the simulation).

    **Returns:** angle mode: [`jaxengine.sensors.AngleSignal`][] [C, N, L]; time mode:
    [`jaxengine.sensors.UniformSignal`][] [N, n].

    !!! example
        ```python
        import jax, jaxengine as je
        from jaxengine.sensors import synthetic_result
        res = synthetic_result(speed_rpm=1500.0, n_cycles=2)
        tr = je.sensors.PressureTransducer(offset_pa=0.5e5, noise_pa=1e3, knock_amplitude_pa=1e5)
        per_deg = je.sensors.pressure_transducer(res, tr, key=jax.random.key(0))
        timed = je.sensors.pressure_transducer(res, tr, key=jax.random.key(0), rate_hz=51200.0)
        ```
    """
    tr = PressureTransducer() if transducer is None else transducer
    fields = _res_fields(res)
    pressure = jnp.asarray(res.pressure)
    if pressure.ndim != 3:
        raise ValueError(
            f"res.pressure must be [cycles, cylinders, samples], got {pressure.shape}."
        )
    temperature = getattr(res, "temperature", None)
    # Effects that are concretely zero are skipped (no scan, no draws); a traced one always runs.
    on = {
        "shock": _active(tr.thermal_shock_pa),
        "offset_std": _active(tr.offset_std_pa),
        "knock": _active(tr.knock_amplitude_pa),
        "noise": _active(tr.noise_pa),
    }
    if temperature is None and on["shock"]:
        raise ValueError(
            "thermal_shock_pa needs res.temperature (gas temperature, K); set thermal_shock_pa=0.0."
        )
    temperature = jnp.asarray(temperature) if on["shock"] else None
    phase = jnp.asarray(res.cylinder_phase_deg)
    n_s = pressure.shape[-1]
    step = 720.0 / n_s
    if rate_hz is None:
        stride = 1
        if resolution_deg is not None:
            stride = resolution_deg / step
            if stride < 1 - 1e-9 or abs(stride - round(stride)) > 1e-6:
                raise ValueError(
                    f"resolution_deg={resolution_deg} is not a multiple of the result's output "
                    "step "
                    f"({step} deg): simulate with output_step_deg={resolution_deg} or a divisor."
                )
            stride = int(round(stride))
        own = _per_angle(fields, pressure, temperature, phase, tr, key, stride, on)
        return AngleSignal(values=own, angle_deg=jnp.asarray(res.crank_angle_deg)[::stride])
    if rate_hz <= 0:
        raise ValueError(f"rate_hz must be positive (Hz), got {rate_hz}.")
    first, tau, valid, n = sample_plan(fields[3], rate_hz, n_samples, samples_per_cycle)
    vals = _in_time(fields, pressure, temperature, phase, tr, key, first, tau, valid, n, on)
    return UniformSignal(values=vals, start_s=0.0, rate_hz=float(rate_hz))
