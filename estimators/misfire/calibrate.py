"""The misfire detector's floor, learnt from cycles known to fire, so that normal cycles are not
flagged.

The adaptive threshold of `segment_time_misfire` is each cylinder's trailing median plus
`k_sigma` robust spreads. On a short record, or where the combustion varies little from cycle to
cycle, the spread is small and an ordinary slow cycle crosses it: a misfire flagged where none
happened. `misfire_floor` sets the threshold's floor above the median (`min_threshold`) from
training cycles whose truth is known: `FLOOR_MARGIN` times the largest excess of a cycle that
fired, kept below half the smallest excess of a cycle that misfired when there are any.
"""

import numpy as np

from estimators.misfire.segment_time import segment_time_misfire


FLOOR_MARGIN = 1.5
"""The floor over the largest excess of a firing training cycle (a new record's firing cycles
spread a little wider than the training ones)."""


def misfire_excess(signal, spec) -> np.ndarray:
    """Each event's deceleration above its cylinder's trailing median, [..., C, n_cyl]
    (dimensionless; NaN where the segment is outside the record)."""
    det = segment_time_misfire(signal, spec, k_sigma=0.0, min_threshold=0.0)
    return np.asarray(det.feature) - np.asarray(det.threshold)


def misfire_floor(excess, misfire_true) -> tuple[float, dict]:
    """(`min_threshold` for `segment_time_misfire`, what it was learnt from) from the excesses
    (`misfire_excess`) of training events and their truth [same shape] (True: misfired).

    !!! example
        ```python
        import numpy as np
        from estimators.misfire.calibrate import misfire_floor
        excess = np.array([0.001, -0.002, 0.003, 0.05])
        floor, facts = misfire_floor(excess, np.array([False, False, False, True]))
        floor        # 0.0045: 1.5 x the largest firing excess, below half the misfire's
        ```
    """
    e = np.asarray(excess, np.float64)
    mis = np.broadcast_to(np.asarray(misfire_true, bool), e.shape)
    ok = np.isfinite(e)
    fired, misfired = e[ok & ~mis], e[ok & mis]
    if fired.size == 0:
        raise ValueError("misfire_floor: no finite firing event to learn the floor from")
    floor = FLOOR_MARGIN * max(float(fired.max()), 0.0)
    facts = {"firing_excess_max": float(fired.max()), "n_firing": int(fired.size)}
    if misfired.size:
        facts["misfire_excess_min"] = float(misfired.min())
        floor = min(floor, 0.5 * float(misfired.min()))
    return floor, facts
