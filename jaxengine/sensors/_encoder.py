"""Optical incremental encoder on the speed-sensor mass (paper 002: 1 deg, 0.1 deg wanted)."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ._interp import vmap_leading
from ._pattern import WheelPattern
from ._toothed_wheel import (
    _res_fields,
    cycle_edge_angles,
    finish_edge_times,
    per_edge_speed,
    times_at_angles,
)


class EncoderSignal(eqx.Module):
    """Line times and speed of an optical encoder, per cycle (jit/vmap/grad stage).

    **Fields** (L = 720 / resolution lines per cycle):
    - `time_rel_s`: [C, L] line time from its cycle's start (s).
    - `speed`: [C, L] resolution / line interval (rad/s); NaN for the record's first line.
    - `angle_deg`: [L] nominal crank angle of each line on cylinder 1's axis (deg).
    - `valid`: [C, L] False outside the recorded angle range.
    """

    time_rel_s: Float[Array, "cycles lines"] = eqx.field(converter=jnp.asarray)
    speed: Float[Array, "cycles lines"] = eqx.field(converter=jnp.asarray)
    angle_deg: Float[Array, " lines"] = eqx.field(converter=jnp.asarray)
    valid: Bool[Array, "cycles lines"] = eqx.field(converter=jnp.asarray)


class EncoderTimes(eqx.Module):
    """Absolute float64 line times of a record (numpy; dataset names are the field names).

    - `encoder_time`: [..., n] line time from the record start (s, float64), quantised to the
      counter.
    - `encoder_angle_deg`: [n] nominal crank angle of the line within its cycle (deg).
    - `encoder_cycle`: [n] cycle of each line.
    """

    encoder_time: np.ndarray = eqx.field(converter=lambda x: np.asarray(x, dtype=np.float64))
    encoder_angle_deg: np.ndarray = eqx.field(converter=np.asarray)
    encoder_cycle: np.ndarray = eqx.field(converter=np.asarray)


def _lines(resolution_deg: float) -> WheelPattern:
    n = 360.0 / resolution_deg
    if resolution_deg <= 0 or abs(n - round(n)) > 1e-9:
        raise ValueError(
            f"resolution_deg must divide 360 (e.g. 1.0 or 0.1 deg), got {resolution_deg}."
        )
    return WheelPattern(n_positions=int(round(n)), missing=(), name=f"encoder-{resolution_deg}")


@eqx.filter_jit
def _encoder(fields, pattern, offset_deg):
    a, t, w, d = fields
    dt = a.dtype
    true, nominal, _ = cycle_edge_angles(
        pattern, jnp.asarray(offset_deg, dt), jnp.zeros(pattern.n_teeth, dt)
    )
    t_rel, valid = times_at_angles(a, t, w, d, true)
    return EncoderSignal(t_rel, per_edge_speed(t_rel, nominal, d), nominal, valid)


def optical_encoder(res, *, resolution_deg: float = 1.0, offset_deg=0.0) -> EncoderSignal:
    """Optical encoder of `resolution_deg` on the speed-sensor mass: line times and speed.

    Lines at `offset_deg + k * resolution_deg` (crank angle, cylinder-1 axis). jit, vmap and grad
    through the edge-time interpolation, as [`jaxengine.sensors.tooth_edges`][].

    !!! example
        ```python
        import jaxengine as je
        from jaxengine.sensors import synthetic_result
        res = synthetic_result(speed_rpm=2000.0, ripple=0.05, n_cycles=2)
        enc = je.sensors.optical_encoder(res, resolution_deg=0.1)
        enc.speed.shape                                     # (2, 7200)
        ```
    """
    fields = _res_fields(res)
    return _encoder(fields, _lines(resolution_deg), jnp.asarray(offset_deg, fields[0].dtype))


def encoder_times(
    res,
    *,
    resolution_deg: float = 1.0,
    offset_deg=0.0,
    timer_hz: float | None = 80e6,
    jitter_s: float = 0.0,
    key=None,
) -> EncoderTimes:
    """Absolute float64 line times of an optical encoder, captured by a `timer_hz` counter.

    Leading batch axes of `res` are kept; see [`jaxengine.sensors.toothed_wheel`][] for timer and
    jitter.

    !!! example
        ```python
        import jaxengine as je
        from jaxengine.sensors import synthetic_result
        res = synthetic_result(speed_rpm=2000.0, n_cycles=2)
        et = je.sensors.encoder_times(res, resolution_deg=1.0, timer_hz=80e6)
        ```
    """
    pattern = _lines(resolution_deg)
    fields = _res_fields(res)
    n_lead = fields[0].ndim - 2
    off = jnp.asarray(offset_deg, fields[0].dtype)
    enc = vmap_leading(lambda *f: _encoder(f, pattern, off), n_lead)(*fields)
    t, keep = finish_edge_times(
        enc.time_rel_s, enc.valid, fields[3], timer_hz=timer_hz, jitter_s=jitter_s, key=key
    )
    n_cyc, n_l = enc.time_rel_s.shape[-2:]
    ang = np.asarray(enc.angle_deg).reshape(-1, n_l)[0]
    return EncoderTimes(
        encoder_time=t,
        encoder_angle_deg=np.tile(ang, n_cyc)[keep],
        encoder_cycle=np.repeat(np.arange(n_cyc), n_l)[keep],
    )
