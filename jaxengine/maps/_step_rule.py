"""The integration step a map's point runs at: the largest the convergence check supports at its
speed (`jaxengine simulate` without `--step`).

The check (tests/jaxengine/test_step_rule.py; float64, prescribed speed, 3 warm-up cycles):
halving the step changes peak pressure by < 0.1 %, its angle and MFB50 by < 0.02 deg, IMEP by
< 0.1 %. Measured on dmb-i4, si-1cyl and changfa-186f at 600-6000 rpm (intake 0.9 bar, spark
20 deg / 18 mg at 20 deg): 1 deg passes from 2000 rpm up (peak pressure within 0.035 %, its angle
within 0.014 deg, IMEP within 0.05 %); at 1500 rpm and below the spark-ignition engines fail it
(peak pressure 0.13-0.46 %), so the slower points keep 0.5 deg, the step every point ran at
before (it passes there too, but for IMEP at 600 rpm: 0.13 %).
"""

import numpy as np


# (lowest speed in rev/min, step in crank deg), fastest band first.
STEP_BANDS: tuple[tuple[float, float], ...] = ((2000.0, 1.0), (0.0, 0.5))


def step_for(speed_rpm, output_step_deg: float = 1.0) -> np.ndarray:
    """The integration step (crank deg) of points at `speed_rpm` (rev/min): the step of the
    speed's band in `STEP_BANDS`, or the largest step below it that divides `output_step_deg`
    (the simulator samples its output on the step's grid).

    !!! example
        ```python
        from jaxengine.maps import step_for
        step_for([800.0, 2000.0, 4500.0])                   # [0.5, 1.0, 1.0]
        step_for([4500.0], output_step_deg=0.5)             # [0.5]: the output grid's step
        ```
    """
    speed = np.atleast_1d(np.asarray(speed_rpm, float))
    out = float(output_step_deg)
    if not out > 0:
        raise ValueError(f"output_step_deg must be > 0, got {output_step_deg}.")
    band = np.full(speed.shape, STEP_BANDS[-1][1])
    for lowest, step in reversed(STEP_BANDS):
        band = np.where(speed >= lowest, step, band)
    # The largest out / k (k whole) not above the band's step: out itself when it is finer.
    k = np.ceil(out / band - 1e-9)
    return out / np.maximum(k, 1.0)


def step_groups(speed_rpm, output_step_deg: float = 1.0) -> dict[float, np.ndarray]:
    """`{step: indices}` of the points at `speed_rpm`, each group run at its `step_for` step.

    !!! example
        ```python
        from jaxengine.maps import step_groups
        step_groups([800.0, 2500.0, 1200.0])    # {0.5: array([0, 2]), 1.0: array([1])}
        ```
    """
    steps = step_for(speed_rpm, output_step_deg)
    return {float(s): np.flatnonzero(steps == s) for s in np.unique(steps)}
