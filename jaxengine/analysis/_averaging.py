"""Crank-angle-synchronous moving average (CASMA) and the N-cycle moving average of features."""

import functools

import jax
import jax.numpy as jnp


@functools.partial(jax.jit, static_argnames=("half",))
def _casma(x, half):
    # Centred running mean over 2 half + 1 samples via a cumulative sum; the window shrinks at the
    # ends so the record keeps its length and no samples are invented.
    n = x.shape[-1]
    c = jnp.concatenate([jnp.zeros_like(x[..., :1]), jnp.cumsum(x, axis=-1)], axis=-1)
    i = jnp.arange(n)
    lo = jnp.clip(i - half, 0, n)
    hi = jnp.clip(i + half + 1, 0, n)
    return (c[..., hi] - c[..., lo]) / (hi - lo)


def casma(signal, crank_angle_deg, *, width_deg=5.0):
    """Crank-angle-synchronous moving average of a trace [..., n] along its crank angle: the mean
    over a centred window of `width_deg` (an odd number of samples, at least 1) on a uniform grid.

    !!! example
        ```python
        import numpy as np, jaxengine as je
        th = np.arange(-360.0, 360.0, 1.0)
        y = je.analysis.casma(np.sin(np.deg2rad(th)) + 0.01 * np.random.randn(720), th)
        ```
    """
    from ._checks import check_trace

    x, t = check_trace(signal, None, crank_angle_deg, uniform=True, min_samples=2)
    step = float(t[1] - t[0])
    half = int(round(width_deg / step / 2.0))
    if 2 * half + 1 > x.shape[-1]:
        raise ValueError(f"casma: width_deg={width_deg} is longer than the trace")
    return _casma(x, half)


@functools.partial(jax.jit, static_argnames=("n", "axis"))
def _moving(x, n, axis):
    x = jnp.moveaxis(x, axis, -1)
    m = x.shape[-1]
    c = jnp.concatenate([jnp.zeros_like(x[..., :1]), jnp.cumsum(x, axis=-1)], axis=-1)
    i = jnp.arange(m)
    lo = jnp.clip(i + 1 - n, 0, m)
    out = (c[..., i + 1] - c[..., lo]) / (i + 1 - lo)
    return jnp.moveaxis(out, -1, axis)


def moving_average(values, *, n=14, axis=0):
    """Trailing (causal) N-cycle moving average of per-cycle features along `axis` (the cycle
    axis), as an ECU would run it; paper 002 smooths MFB50 over 14 cycles. The first n-1 outputs
    average the cycles seen so far. NaNs (misfires) propagate: drop or fill them first.

    !!! example
        ```python
        import jax.numpy as jnp, jaxengine as je
        je.analysis.moving_average(jnp.arange(20.0), n=14)[-1]   # mean of 6..19 = 12.5
        ```
    """
    x = jnp.asarray(values)
    if n < 1:
        raise ValueError(f"moving_average: n={n} must be at least 1")
    if x.ndim == 0:
        raise ValueError("moving_average needs a cycle axis")
    return _moving(x, int(n), int(axis) % x.ndim)
