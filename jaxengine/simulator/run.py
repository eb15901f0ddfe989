"""`simulate`: the option checks and the jit boundary of the engine simulation.

The cycle scan is `jaxengine.simulator.cycle_scan`, the result's assembly
`jaxengine.simulator.assemble`.
"""

import jax
import jax.numpy as jnp
import numpy as np

from jaxengine.physics.combustion import Wiebe
from jaxengine.simulator.checks import check_options, check_spec
from jaxengine.simulator.cycle_scan import SimOptions, scan_cycles
from jaxengine.simulator.dynamics import Flags
from jaxengine.simulator.operating_point import OperatingPoint, check_operating_point
from jaxengine.simulator.result import SimResult
from jaxengine.simulator.solvers import DiffraxReference, LinearlyImplicitTrapezoid


def simulate(
    spec,
    op: OperatingPoint,
    *,
    n_cycles: int = 10,
    key,
    step_deg: float = 0.5,
    output_step_deg: float = 1.0,
    warmup_cycles: int = 3,
    motored: bool = False,
    heat_transfer: bool = True,
    gas_exchange: bool = True,
    speed_mode: str | None = None,
    solver=None,
    wiebe: Wiebe | None = None,
    misfire=None,
    schedule: OperatingPoint | None = None,
    throw: bool = False,
    hook=None,
) -> SimResult:
    """Simulate `n_cycles` recorded engine cycles at one operating point.

    **Arguments:**
    - `spec`: an `EngineSpec` (`je.presets.get(name)`); `op`: an `OperatingPoint`.
    - `n_cycles`: recorded 720-deg cycles; `warmup_cycles` run first without recording (all
      but the last with the speed held, so the dynamometer starts from the engine's own torque).
    - `key`: a `jax.random` key for cycle-to-cycle variation and random misfire.
    - `step_deg`: integration step (crank degrees); `output_step_deg`: sample step of the result.
    - `motored`: no combustion (implies `speed_mode="prescribed"`); `heat_transfer`,
      `gas_exchange`: switch those physics off for checks (valves shut when off).
    - `speed_mode`: "dyno" (a cycle-synchronous speed controller holds the mean speed) or
      "prescribed" (the load mass turns at the set speed, which also motors the engine).
    - `solver`: `je.LinearlyImplicitTrapezoid()` (default, fast) or `je.DiffraxReference(...)`.
    - `wiebe`: explicit combustion laws, a `Wiebe` with fields broadcastable to
      [n_cycles, n_cyl]; replaces the correlations and cycle-to-cycle variation (heat released
      = `energy_j` * dx_b). `misfire`: [n_cycles, n_cyl] burn limits (1 normal, 0 misfire).
    - `schedule`: a transient, an `OperatingPoint` with a leading [n_cycles] axis: recorded
      cycle k runs at `schedule[k]` (speed set-point, manifolds, timing, mixture), continuing
      from the state of cycle k-1; `op` is the warm-up point (usually `schedule[0]`).
    - `throw`: raise if the result code is not 0 (under vmap: if any element failed).
    - `hook`: a per-cycle hook (`jaxengine.simulator.cycle_hook`, e.g. the closed loop of
      `je.simulate_closed_loop`); with one, the return is `(SimResult, hook outputs)`.

    **Returns:** a `SimResult` (its fields and units are documented there).

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je
        spec = je.presets.get("dmb-i4")
        op = je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.8, spark_advance_deg=25.0)
        res = je.simulate(spec, op, n_cycles=5, key=jax.random.key(0))
        ops = je.OperatingPoint(speed_rpm=jnp.array([1500.0, 3000.0]),
                                intake_pressure_bar=jnp.array([0.6, 0.9]))
        keys = jax.random.split(jax.random.key(0), 2)
        batch = jax.vmap(lambda o, k: je.simulate(spec, o, n_cycles=5, key=k))(ops, keys)
        ```
    """
    check_spec(spec)
    check_operating_point(op)
    if schedule is not None:
        check_operating_point(schedule)
        lead = {np.shape(getattr(schedule, f))[:1] for f in ("speed_rpm", "afr")}
        if lead != {(int(n_cycles),)}:
            raise ValueError(
                f"schedule must have a leading axis of n_cycles={n_cycles} on every "
                f"field, got {sorted(lead)}; build it with je.maps.ramp / hold."
            )
    check_options(
        spec,
        n_cycles=n_cycles,
        warmup_cycles=warmup_cycles,
        step_deg=step_deg,
        output_step_deg=output_step_deg,
        speed_mode=speed_mode,
    )
    if speed_mode is None:
        speed_mode = "prescribed" if motored else "dyno"
    if solver is None:
        solver = LinearlyImplicitTrapezoid()
    if not isinstance(solver, (LinearlyImplicitTrapezoid, DiffraxReference)):
        raise ValueError(
            "solver must be je.LinearlyImplicitTrapezoid() or je.DiffraxReference(...), "
            f"got {type(solver).__name__}."
        )
    flags = Flags(
        combustion=not motored,
        heat_transfer=bool(heat_transfer),
        gas_exchange=bool(gas_exchange),
        explicit_energy=wiebe is not None,
    )
    static = SimOptions(
        n_cycles=int(n_cycles),
        warmup_cycles=int(warmup_cycles),
        step_deg=float(step_deg),
        output_step_deg=float(output_step_deg),
        flags=flags,
        prescribed=speed_mode == "prescribed",
        throw=bool(throw),
    )
    if wiebe is not None:
        shape = (static.n_cycles, spec.n_cylinders)
        wiebe = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(jnp.asarray(x, float), shape), wiebe
        )
    if misfire is not None:
        misfire = jnp.broadcast_to(jnp.asarray(misfire, float), (static.n_cycles, spec.n_cylinders))
    # with a hook: (SimResult, hook outputs), as documented above
    return scan_cycles(spec, op, key, wiebe, misfire, schedule, solver, static, hook)  # pyright: ignore[reportReturnType]
