"""Cycle features: peak pressure and its angle, maximum pressure-rise rate, COV of IMEP."""

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._checks import check_trace


def _parabolic_peak(y, theta):
    """Maximum of y [..., n] and its angle, refined by the parabola through the peak sample and
    its neighbours (exact for a locally quadratic peak; falls back to the sample at the ends)."""
    n = y.shape[-1]
    i = jnp.argmax(y, axis=-1)
    j = jnp.clip(i, 1, n - 2)
    ym, y0, yp = (jnp.take_along_axis(y, (j + k)[..., None], axis=-1)[..., 0] for k in (-1, 0, 1))
    tm, t0, tp = theta[j - 1], theta[j], theta[j + 1]
    # Vertex of the parabola through three (possibly unevenly spaced) points.
    d1 = (y0 - ym) / (t0 - tm)
    d2 = (yp - y0) / (tp - t0)
    curv = (d2 - d1) / (tp - tm)  # half the second derivative
    interior = (i == j) & (curv < 0)
    safe = jnp.where(interior, curv, -1.0)
    t_star = 0.5 * (tm + t0) - d1 / (2 * safe)
    t_star = jnp.clip(t_star, tm, tp)
    y_star = y0 + d1 * (t_star - t0) + curv * (t_star - t0) * (t_star - tm)
    t_out = jnp.where(interior, t_star, theta[i])
    y_out = jnp.where(interior, jnp.maximum(y_star, y0), jnp.max(y, axis=-1))
    return y_out, t_out


@jax.jit
def _peak_pressure(p, theta):
    return _parabolic_peak(p, theta)


def peak_pressure(pressure_pa, crank_angle_deg):
    """Peak pressure (Pa) and its angle (deg after firing TDC), refined between samples by a
    parabola. Returns `(pmax_pa [...], pmax_deg [...])`.

    !!! example
        ```python
        import numpy as np, jaxengine as je
        th = np.arange(-30.0, 30.0, 1.0)
        pmax, at = je.analysis.peak_pressure(50e5 - 1e3 * (th - 7.3) ** 2, th)
        float(at)   # 7.3
        ```
    """
    p, t = check_trace(pressure_pa, None, crank_angle_deg, min_samples=3)
    return _peak_pressure(p, t)


@jax.jit
def _rise_rate(p, theta):
    dp = jnp.gradient(p, theta, axis=-1)  # Pa/deg, second order on uneven grids too
    return _parabolic_peak(dp, theta)


def max_pressure_rise_rate(pressure_pa, crank_angle_deg):
    """Maximum pressure-rise rate dp/dtheta (Pa/deg) and its angle (deg), from central
    differences, refined by a parabola. Returns `(rate_pa_per_deg [...], angle_deg [...])`.

    !!! example
        ```python
        import numpy as np, jaxengine as je
        th = np.arange(-30.0, 30.0, 1.0)
        rate, at = je.analysis.max_pressure_rise_rate(1e5 * np.tanh(th / 5.0), th)
        float(rate)   # ~ 2e4 Pa/deg at 0 deg
        ```
    """
    p, t = check_trace(pressure_pa, None, crank_angle_deg, min_samples=3)
    return _rise_rate(p, t)


def cov_imep(imep_pa, *, axis=0) -> Float[Array, "..."]:
    """Coefficient of variation of IMEP over cycles, in percent: 100 std / mean along `axis`
    (the cycle axis, sample standard deviation).

    !!! example
        ```python
        import jax.numpy as jnp, jaxengine as je
        je.analysis.cov_imep(jnp.array([9e5, 10e5, 11e5]))   # 10 %
        ```
    """
    x = jnp.asarray(imep_pa)
    if x.shape[axis] < 2:
        raise ValueError(f"cov_imep needs at least 2 cycles along axis {axis}, got shape {x.shape}")
    return 100.0 * jnp.std(x, axis=axis, ddof=1) / jnp.mean(x, axis=axis)
