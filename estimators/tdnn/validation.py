"""A TDNN's validation score beside the baselines it must beat, on the same samples.

The TDNN's validation R2 is taken over the last part of each record (`fit.fit_tdnn`). B0 and B1
(`estimators.baselines`) predict those samples from the training part's cycles: the crank angle of
every sample is the integral of the record's own speed (its origin is arbitrary, so each
record's mean cycle is aligned on its pressure peak), the mean cycle is taken over 1 deg bins of
the 720 deg cycle, and read back at each validation sample's angle. B0 averages all training
records' aligned mean cycles; B1 those of the records of the same operating point.
"""

from collections.abc import Hashable, Sequence

import numpy as np


N_BINS = 720  # 1 deg bins over the four-stroke cycle


def crank_angle_deg(speed, rate_hz: float) -> np.ndarray:
    """Crank angle (deg, continuous, 0 at the first sample) of a speed record (rad/s) sampled at
    `rate_hz`, by the trapezoidal rule.

    !!! example
        ```python
        import numpy as np
        from estimators.tdnn.validation import crank_angle_deg
        crank_angle_deg(np.full(5, 2 * np.pi), 4.0)[-1]     # 360.0: one turn in one second
        ```
    """
    w = np.asarray(speed, np.float64)
    step = 0.5 * (w[1:] + w[:-1]) / rate_hz
    return np.rad2deg(np.concatenate([[0.0], np.cumsum(step)]))


def _binned_mean(angle, y):
    b = np.mod(np.floor(angle), N_BINS).astype(int)
    total = np.bincount(b, weights=y, minlength=N_BINS)
    count = np.bincount(b, minlength=N_BINS)
    have = count > 0
    grid = np.arange(N_BINS, dtype=np.float64)
    return np.interp(grid, grid[have], total[have] / count[have], period=N_BINS)


def baseline_predictions(learn, val, rate_hz: float, points: Sequence[Hashable]):
    """B0 and B1 predictions of every validation record: ({"B0": [y0, ...], "B1": [...]}).

    **Arguments:** `learn`, `val`: (speed [n] rad/s, pressure [n] Pa) pairs, the training and the
    validation part of each record, the validation part following its training part in time;
    `points` [n_records]: each record's nominal operating point (records of one point share B1).
    """
    means, shifts, angles = [], [], []
    for (xl, yl), (xv, _) in zip(learn, val, strict=True):
        a = crank_angle_deg(np.concatenate([xl, xv]), rate_hz)
        m = _binned_mean(a[: len(xl)], np.asarray(yl, np.float64))
        shift = int(np.argmax(m))
        means.append(np.roll(m, -shift))
        shifts.append(shift)
        angles.append(a[len(xl) :])
    b0 = np.mean(means, axis=0)
    keys = list(points)
    out: dict[str, list] = {"B0": [], "B1": []}
    for i, a in enumerate(angles):
        b1 = np.mean([m for m, k in zip(means, keys, strict=True) if k == keys[i]], axis=0)
        grid = np.arange(N_BINS + 1, dtype=np.float64)
        at = np.mod(a - shifts[i], N_BINS)
        for name, cycle in (("B0", b0), ("B1", b1)):
            out[name].append(np.interp(at, grid, np.r_[cycle, cycle[0]]))
    return out


def validation_r2(model, learn, val, points: Sequence[Hashable]) -> dict[str, float]:
    """Mean R2 over the validation records of the TDNN (`"model"`), B0 and B1, each on the
    samples the TDNN predicts (after its first K - 1 - lead samples; `fit.evaluate_r2`'s).

    !!! example
        ```python
        import jax, numpy as np, fit
        from estimators.tdnn.validation import validation_r2
        t = np.arange(24000) / 10240.0
        half = 150.0 * t                                    # half the crank angle (rad)
        x = 300 + np.sin(half)                              # speed ripple, once a cycle
        y = 1e5 * (2 + np.cos(half - 0.3)) * (1 + 0.05 * np.sin(0.3 * half))  # varies
        learn, val = [(x[:18000], y[:18000])], [(x[18000:], y[18000:])]
        model, _ = fit.fit_tdnn(learn, 400, val_records=val, steps=0)
        validation_r2(model, learn, val, ["one point"])     # model, B0, B1 (the mean cycle)
        ```
    """
    import jax.numpy as jnp

    base = baseline_predictions(learn, val, model.rate_hz, points)
    scores: dict[str, list] = {"model": [], "B0": [], "B1": []}
    for i, (x, y) in enumerate(val):
        p = np.asarray(model(jnp.asarray(x)))
        o = model.offset
        t = np.asarray(y, np.float64)[o : o + p.size]
        ss = np.sum((t - t.mean()) ** 2)
        for name, pred in (("model", p), ("B0", base["B0"][i]), ("B1", base["B1"][i])):
            pred = pred[: p.size] if name == "model" else pred[o : o + p.size]
            scores[name].append(1.0 - np.sum((t - pred) ** 2) / ss)
    return {k: float(np.mean(v)) for k, v in scores.items()}
