"""Indicated mean effective pressure from the cyclic integral of p dV."""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._checks import check_trace


def _closed_work(p, v):
    # Trapezoid rule around the closed loop, the segment from the last sample back to the first
    # included (a full 720 deg record closes on itself; a partial window closes by a chord).
    p_next = jnp.roll(p, -1, axis=-1)
    v_next = jnp.roll(v, -1, axis=-1)
    return jnp.sum(0.5 * (p + p_next) * (v_next - v), axis=-1)


@jax.jit
def _imep(p, v):
    v = jnp.broadcast_to(v, p.shape)
    vd = jnp.max(v, axis=-1) - jnp.min(v, axis=-1)
    return _closed_work(p, v) / vd


def imep(pressure_pa, volume_m3) -> Float[Array, "..."]:
    """Net IMEP (Pa): the closed integral of p dV over the cycle the arrays cover, divided by the
    swept volume max(V) - min(V). Arrays are [..., n_samples] (volume may be [n_samples]).

    For a partial record (IVC..EVO only) the loop is closed by a chord: that is not a net IMEP,
    and `jaxengine analyze` flags it as partial.

    !!! example
        ```python
        import jax.numpy as jnp, jaxengine as je
        th = jnp.arange(-360.0, 360.0, 1.0)
        v = je.kinematics.volume(th, bore=0.08, stroke=0.07, conrod=0.13, compression_ratio=10.0)
        je.analysis.imep(1e5 * (v.min() / v) ** 1.3, v)   # ~0 Pa: compression = expansion
        ```
    """
    p, v = check_trace(pressure_pa, volume_m3, min_samples=3)
    return _imep(p, v)


class ImepParts(eqx.Module):
    """Gross IMEP (compression + expansion, -180..180 deg), PMEP (pumping loss, positive when the
    gas-exchange loop takes work) and net = gross - pmep, all Pa, shape [...]."""

    gross: Float[Array, "..."]
    pmep: Float[Array, "..."]
    net: Float[Array, "..."]


def _segment_work(p, v, theta, lo, hi):
    """Trapezoid p dV over the part of each sample segment inside [lo, hi] deg (linear in theta
    within a segment, so boundaries between samples are handled exactly)."""
    t0, t1 = theta[:-1], theta[1:]
    a = jnp.clip(t0, lo, hi)
    b = jnp.clip(t1, lo, hi)
    fa = (a - t0) / (t1 - t0)
    fb = (b - t0) / (t1 - t0)
    p0, p1 = p[..., :-1], p[..., 1:]
    v0, v1 = v[..., :-1], v[..., 1:]
    pa, pb = p0 + fa * (p1 - p0), p0 + fb * (p1 - p0)
    va, vb = v0 + fa * (v1 - v0), v0 + fb * (v1 - v0)
    return jnp.sum(0.5 * (pa + pb) * (vb - va), axis=-1)


@jax.jit
def _imep_parts(p, v, theta):
    v = jnp.broadcast_to(v, p.shape)
    vd = jnp.max(v, axis=-1) - jnp.min(v, axis=-1)
    net = _closed_work(p, v) / vd
    gross = _segment_work(p, v, theta, -180.0, 180.0) / vd
    return ImepParts(gross=gross, pmep=gross - net, net=net)


def imep_parts(pressure_pa, volume_m3, crank_angle_deg) -> ImepParts:
    """Gross IMEP over -180..180 deg (compression and expansion strokes), PMEP and net IMEP (Pa).

    `crank_angle_deg` [n_samples] in degrees after firing TDC; the record should cover the whole
    cycle (for a partial record gross is the part of -180..180 the data covers).

    !!! example
        ```python
        import numpy as np, jaxengine as je
        from jaxengine.analysis import synthetic_cycle
        th = np.arange(-360.0, 360.0, 1.0)
        tr = synthetic_cycle(th)
        parts = je.analysis.imep_parts(tr["pressure"], tr["volume"], th)
        float(parts.gross), float(parts.pmep)
        ```
    """
    p, v, t = check_trace(pressure_pa, volume_m3, crank_angle_deg, min_samples=3)
    return _imep_parts(p, v, t)
