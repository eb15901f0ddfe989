"""Cam sensor (one pattern per 720 deg) and the 4-stroke phase from crank and cam together."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._decode import WheelDecoding
from ._interp import vmap_leading
from ._toothed_wheel import _res_fields, finish_edge_times, times_at_angles


class CamWheel(eqx.Module):
    """A cam trigger: edges at fixed crank angles once per 720 deg cycle.

    **Fields:**
    - `edge_deg`: [n_cam] crank angles of the cam edges (deg, cylinder-1 axis, in [-360, 360)).
      The default single edge at -60 deg sits before cylinder 1's firing TDC. The pattern must
      differ between the two crank revolutions, or the phase stays unknown.

    !!! example
        ```python
        import jaxengine as je
        cam = je.sensors.CamWheel(edge_deg=[-60.0])            # one tooth
        cam4 = je.sensors.CamWheel(edge_deg=[-330.0, -150.0, -120.0, 210.0])
        ```
    """

    edge_deg: Float[Array, " cam"] = eqx.field(converter=jnp.asarray)

    def __init__(self, edge_deg=(-60.0,)):
        e = jnp.atleast_1d(jnp.asarray(edge_deg, dtype=jnp.result_type(float)))
        self.edge_deg = jnp.sort(e)


class CamTimes(eqx.Module):
    """Absolute float64 cam edge times (numpy; dataset names are the field names).

    - `cam_time`: [..., n] edge time from the record start (s, float64).
    - `cam_angle_deg`: [n] crank angle of the edge within its cycle (deg, cylinder-1 axis).
    - `cam_cycle`: [n] cycle of each edge.
    """

    cam_time: np.ndarray = eqx.field(converter=lambda x: np.asarray(x, dtype=np.float64))
    cam_angle_deg: np.ndarray = eqx.field(converter=np.asarray)
    cam_cycle: np.ndarray = eqx.field(converter=np.asarray)


class EnginePhase(eqx.Module):
    """Crank edges placed in the 4-stroke cycle (numpy).

    - `crank_angle_deg`: per crank edge, its nominal crank angle on cylinder 1's axis in [-360, 360)
      (deg); NaN where the tooth or the phase is unknown.
    - `cycle`: per crank edge, the 4-stroke cycle counter (0 for the cycle of the first known
      edge); -1 where unknown.
    - `revolution_in_cycle`: per crank edge, 0 for the revolution holding -360..0, 1 for 0..360;
      -1 where unknown.
    """

    crank_angle_deg: np.ndarray = eqx.field(converter=lambda x: np.asarray(x, dtype=np.float64))
    cycle: np.ndarray = eqx.field(converter=np.asarray)
    revolution_in_cycle: np.ndarray = eqx.field(converter=np.asarray)


@eqx.filter_jit
def _cam_edges(fields, edges, n_lead):
    return vmap_leading(lambda a, t, w, d: times_at_angles(a, t, w, d, edges), n_lead)(*fields)


def cam_sensor(
    res,
    cam: CamWheel | None = None,
    *,
    timer_hz: float | None = 1e6,
    jitter_s: float = 0.0,
    key=None,
) -> CamTimes:
    """Edge times of a cam sensor on the record (float64, quantised like the crank timer).

    The cam is driven from the crank, so its edges are timed on the sensor mass's angle at the
    given crank angles.

    !!! example
        ```python
        import jaxengine as je
        from jaxengine.sensors import synthetic_result
        res = synthetic_result(speed_rpm=1500.0, n_cycles=3)
        ct = je.sensors.cam_sensor(res, je.sensors.CamWheel(edge_deg=[-60.0]))
        ct.cam_time                                          # one edge per cycle
        ```
    """
    cam = CamWheel() if cam is None else cam
    fields = _res_fields(res)
    n_lead = fields[0].ndim - 2
    edges = jnp.asarray(cam.edge_deg, fields[0].dtype)
    t_rel, valid = _cam_edges(fields, edges, n_lead)
    t, keep = finish_edge_times(
        t_rel, valid, fields[3], timer_hz=timer_hz, jitter_s=jitter_s, key=key
    )
    n_cyc, n_e = t_rel.shape[-2:]
    return CamTimes(
        cam_time=t,
        cam_angle_deg=np.tile(np.asarray(cam.edge_deg), n_cyc)[keep],
        cam_cycle=np.repeat(np.arange(n_cyc), n_e)[keep],
    )


def engine_phase(
    decoding: WheelDecoding, cam_time_s, *, wheel_offset_deg, cam: CamWheel | None = None
) -> EnginePhase:
    """Place each decoded crank edge in the 720 deg cycle with a cam signal, as an ECU does.

    Each cam edge is located in the crank revolution it falls in (wheel angle from the decoded
    teeth), matched to the nearest cam edge of the pattern by wheel angle, which says whether that
    revolution is the first or the second of the cycle; revolutions alternate, and a vote over all
    cam edges fixes the parity.

    **Arguments:**
    - `decoding`: from [`jaxengine.sensors.decode_wheel`][].
    - `cam_time_s`: cam edge times (s, float64).
    - `wheel_offset_deg`: the wheel's `offset_deg` (crank angle of tooth 0's edge).
    - `cam`: the [`jaxengine.sensors.CamWheel`][] (default single edge at -60 deg).

    **Raises:** `ValueError` if the cam pattern is alike in both revolutions or no cam edge falls
    on a decoded revolution.

    !!! example
        ```python
        import jaxengine as je
        from jaxengine.sensors import synthetic_result
        res = synthetic_result(speed_rpm=1500.0, n_cycles=3)
        wheel = je.sensors.ToothedWheel("60-2", offset_deg=-84.0)
        dec = je.sensors.decode_wheel(je.sensors.toothed_wheel(res, wheel).tooth_time)
        ph = je.sensors.engine_phase(dec, je.sensors.cam_sensor(res).cam_time,
                                     wheel_offset_deg=-84.0)
        ```
    """
    cam = CamWheel() if cam is None else cam
    cam_deg = np.asarray(cam.edge_deg, dtype=np.float64)
    off = float(wheel_offset_deg)
    # Where each pattern cam edge sits: wheel angle from tooth 0 and which revolution (0/1) of
    # the cycle, counting revolutions of the wheel from the tooth-0 pass at or after -360 deg.
    first0 = -360.0 + (off + 360.0) % 360.0
    rel = cam_deg - first0
    cam_rev = np.floor(rel / 360.0).astype(np.int64) % 2
    cam_wheel = rel % 360.0
    sig = [sorted(np.round(cam_wheel[cam_rev == h], 6)) for h in (0, 1)]
    if sig[0] == sig[1]:
        raise ValueError(
            "cam.edge_deg: the cam pattern is the same in both crank revolutions, so it cannot "
            "tell "
            "the 4-stroke phase; place its edges asymmetrically (e.g. a single edge)."
        )
    ct = np.asarray(cam_time_s, dtype=np.float64).reshape(-1)
    ct = ct[np.isfinite(ct)]
    t = decoding.time_s
    known = decoding.tooth_index >= 0
    kt, ka, kr = t[known], decoding.angle_deg[known], decoding.revolution[known]
    votes = np.zeros(2)
    pitch = decoding.pattern.pitch_deg
    for tc in ct:
        j = np.searchsorted(kt, tc) - 1
        if j < 0 or j + 1 >= kt.size or kr[j] < 0:
            continue
        # Wheel angle at the cam edge, linear between the neighbouring teeth.
        a = ka[j] + (ka[j + 1] - ka[j]) * (tc - kt[j]) / (kt[j + 1] - kt[j])
        w_ang = a - 360.0 * kr[j]
        rev = kr[j] + int(np.floor(w_ang / 360.0))
        w_ang %= 360.0
        d = np.abs((cam_wheel - w_ang + 180.0) % 360.0 - 180.0)
        m = int(np.argmin(d))
        if d[m] > 2.0 * pitch:
            continue
        votes[(cam_rev[m] - rev) % 2] += 1
    if votes.sum() == 0:
        raise ValueError(
            "cam_time_s: no cam edge falls on a decoded crank revolution; check wheel_offset_deg "
            "and the cam pattern, or record longer."
        )
    parity = int(np.argmax(votes))
    k = np.maximum(decoding.tooth_index, 0)
    rev_all = decoding.revolution
    h = (rev_all + parity) % 2  # revolution of the cycle, counted from tooth 0 at first0
    ang = first0 + decoding.pattern.tooth_angle_deg[k] + 360.0 * h
    # The second revolution's last teeth can lie beyond 360: they open the next cycle.
    wraps = ang >= 360.0
    ang = np.where(wraps, ang - 720.0, ang)
    cyc_raw = (rev_all + parity) // 2 + wraps.astype(np.int64)
    ok = known & (rev_all >= -1)
    crank = np.where(ok, ang, np.nan)
    cycle = np.where(ok, cyc_raw - (cyc_raw[ok].min() if ok.any() else 0), -1)
    rev_in_cycle = np.where(ok, (ang >= 0.0).astype(np.int64), -1)
    return EnginePhase(crank_angle_deg=crank, cycle=cycle, revolution_in_cycle=rev_in_cycle)
