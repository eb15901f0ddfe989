"""Tuning a spark loop by gradient descent through the simulator.

- `transients`: the speed, load, fuel, temperature and injector transients, for tuning and for
  held-out scoring.
- `tuning`: `run_transients`, `loop_cost` and `tune_pi`.
"""

from .transients import (
    Transient as Transient,
    held_out_transients as held_out_transients,
    stack as stack,
    training_transients as training_transients,
    transient as transient,
)
from .tuning import (
    loop_cost as loop_cost,
    run_transients as run_transients,
    tune_pi as tune_pi,
)
