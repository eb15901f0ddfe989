"""What the cycle scan hands a per-cycle hook (closed-loop control) and what it asks of one.

A hook is an `eqx.Module` with four methods, called inside the scan's `jax.jit`:

- `init(spec, op, n_out) -> state`: the hook's state before the first warm-up cycle;
- `actuate(op_k, state) -> op_k`: the operating point of the next cycle (e.g. its spark);
- `combustion(w, state) -> w`: the next cycle's combustion laws, after the correlations and
  cycle-to-cycle variation (e.g. a fuel that burns faster);
- `update(state, record, recording) -> (state, out)`: after the cycle; `recording` is False in
  the warm-up, where the hook should only follow the signals; `out` is stacked over the
  recorded cycles and returned beside the `SimResult`.

`jaxengine.control.ClosedLoop` is the hook of `je.simulate_closed_loop`.
"""

from typing import NamedTuple

from jaxtyping import Array, Float

from jaxengine.physics.combustion import Wiebe


class CycleRecord(NamedTuple):
    """One integrated 720-deg cycle, on cylinder 1's axis (-360 .. 360 - output step, deg).

    **Fields:** `pressure` [n_out, n_cyl] (Pa); `omega` [n_out, n_masses] (rad/s); `time`
    [n_out] (s); `wiebe`: the cycle's combustion laws [n_cyl] (own-cycle angles); `op`: the
    cycle's operating point; `duration_s`: the cycle's duration (s); `work_j` [n_cyl]: p dV over
    this integration window (J).
    """

    pressure: Float[Array, "samples cyl"]
    omega: Float[Array, "samples masses"]
    time: Float[Array, " samples"]
    wiebe: Wiebe
    op: object
    duration_s: Float[Array, ""]
    work_j: Float[Array, " cyl"]
