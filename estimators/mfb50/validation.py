"""The MFB50 sensor against its baselines on held-out cycles, and the flag rates it promises.

Training holds out the last cycles of every operating point. On them the sensor's per-cycle MFB50
error (RMSE, deg, against the bench label) is set beside B0 (the mean label of all training
cycles) and B1 (the mean label of the training cycles of the same operating point: the map), and
the rates at which those in-range, normal cycles are flagged out of region or as misfires are
measured against the rates stated here.
"""

from collections.abc import Hashable, Sequence

import numpy as np


OUT_OF_REGION_RATE = 0.05
"""At most this share of held-out, normal cycles of the training points is flagged out of
region."""
MISFIRE_FALSE_ALARM_RATE = 0.01
"""At most this share of held-out cycles that fired is flagged as a misfire."""


def split_cycles(n_cycles: int, val_fraction: float) -> np.ndarray:
    """[n_cycles] True for the held-out (validation) cycles: the last `val_fraction` of them, at
    least one, and at least one left to learn from.

    !!! example
        ```python
        from estimators.mfb50.validation import split_cycles
        split_cycles(8, 0.25)      # the last 2 of 8 cycles held out
        ```
    """
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
    if n_cycles < 2:
        raise ValueError(f"{n_cycles} cycle per point: at least 2 are needed to hold one out")
    n_val = min(max(1, int(round(val_fraction * n_cycles))), n_cycles - 1)
    return np.arange(n_cycles) >= n_cycles - n_val


def validation_rmse(pred, label, usable, held_out, points: Sequence[Hashable]) -> dict[str, float]:
    """RMSE (deg) on the held-out, usable cycles of the sensor (`"model"`), B0 and B1.

    **Arguments:** `pred`, `label` [n_ops, C, n_cyl] (deg), `usable` [n_ops, C, n_cyl] (finite,
    not misfired), `held_out` [C] or [n_ops, C] (`split_cycles`), `points` [n_ops] the nominal
    operating point of each (records of the same point share B1).

    !!! example
        ```python
        import numpy as np
        from estimators.mfb50.validation import validation_rmse
        label = np.array([[[10.0], [12.0], [11.0]], [[20.0], [22.0], [21.0]]])   # 2 points
        held = np.array([False, False, True])
        s = validation_rmse(label + 0.1, label, np.isfinite(label), held, ["a", "b"])
        s["model"] < s["B1"] < s["B0"]            # True
        ```
    """
    p, y = np.asarray(pred, np.float64), np.asarray(label, np.float64)
    ok = np.asarray(usable, bool) & np.isfinite(p) & np.isfinite(y)
    held = np.asarray(held_out, bool)
    held = held[None, :, None] if held.ndim == 1 else held[:, :, None]
    learn, val = ok & ~held, ok & held
    if not val.any():
        raise ValueError("no usable held-out cycle to validate on; record more cycles per point")
    b0 = float(y[learn].mean())
    b1 = np.full(y.shape, b0)
    keys = list(points)
    for key in set(keys):
        rows = np.array([k == key for k in keys])
        if learn[rows].any():
            b1[rows] = y[rows][learn[rows]].mean()
    rmse = lambda e: float(np.sqrt(np.mean(e[val] ** 2)))
    return {"model": rmse(p - y), "B0": rmse(b0 - y), "B1": rmse(b1 - y)}


def flag_rate(flags, normal) -> float:
    """The share of `normal` cycles that `flags` marks (NaN when there are none)."""
    f, n = np.asarray(flags, bool), np.asarray(normal, bool)
    return float(f[n].mean()) if n.any() else float("nan")
