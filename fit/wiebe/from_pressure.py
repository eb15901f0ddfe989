"""Wiebe identification from cylinder pressure: per cycle and cylinder, batched with vmap.

Each trace between IVC and EVO is fitted through the closed-cycle model
(`jaxengine.reduced.closed_cycle`) by Levenberg-Marquardt with a forward-mode Jacobian (five
columns: start, log duration, m, energy, log of the pressure at IVC; the double Wiebe adds the
premixed split, its a's and shape fixed).
The start comes from `je.analysis.wiebe_from_mfb` on the gross heat-release MFB, the energy from
the gross heat release. Thousands of traces run as one vmapped, jitted computation.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp

import jaxengine as je
from fit.wiebe.cases import initial_guess, pressure_cases
from fit.wiebe.from_speed import identify_wiebe_from_speed
from fit.wiebe.law import WiebeFit, fraction_angle
from jaxengine.reduced.closed_cycle import ClosedCycle, pressure_trace


def unpack_parameters(x, ref):
    """The scaled unknowns `x` [5 or 6] (start deg, log duration, m, energy / `ref[0]`,
    log(p0 / `ref[1]`), premixed split) -> (the law [5]: start deg, duration deg, m, energy J,
    premixed fraction; the pressure at the window start p0, Pa)."""
    start = x[0]
    duration = jnp.exp(x[1])
    m = x[2]
    energy = x[3] * ref[0]
    beta = x[5] if x.shape[0] > 5 else jnp.zeros_like(start)
    return jnp.stack([start, duration, m, energy, beta]), ref[1] * jnp.exp(x[4])


def _lm_trace(spec, cyc, meas, x0, ref, weight, iterations, tol):
    """Levenberg-Marquardt on one trace (fixed iteration count, vmapped by the caller)."""

    def resid(x):
        prm, p0 = unpack_parameters(x, ref)
        return (pressure_trace(spec, cyc, prm, p0) - meas) * weight

    n = x0.shape[0]

    def linearised(x):
        """(residual, Jacobian) at x from one forward-mode pass (the residual is its primal)."""
        jac, r = jax.jacfwd(lambda v: (resid(v),) * 2, has_aux=True)(x)
        return r, jac

    def body(state, first):
        # the residual and Jacobian at x come with the state: both were formed when x was tried,
        # so a step costs one forward pass with its n tangents, not that plus two more passes.
        # `first` (the scan's first pass): only linearise at x0, so the compiled program holds
        # one linearisation, not one before the loop and one in it
        x, lam, cost, dx_last, r, jac = state
        jtj = jac.T @ jac
        g = jac.T @ r
        d = jnp.diag(jtj) + 1e-12
        step = -jnp.linalg.solve(jtj + lam * jnp.diag(d), g)
        new = x + step
        new = new.at[1].set(jnp.clip(new[1], math.log(3.0), math.log(200.0)))
        new = new.at[2].set(jnp.clip(new[2], 0.05, 8.0))
        if n > 5:
            new = new.at[5].set(jnp.clip(new[5], 0.0, 0.95))
        new = jnp.where(first, x, new)
        r_new, jac_new = linearised(new)
        c_new = jnp.sum(r_new**2)
        c_new = jnp.where(first & ~jnp.isfinite(c_new), jnp.inf, c_new)
        better = first | (jnp.isfinite(c_new) & (c_new < cost))
        keep = lambda a, b: jnp.where(better, a, b)
        # size of the last accepted step; a rejected step at huge damping means x is the minimum
        dx = jnp.where(better, jnp.max(jnp.abs(new - x)), jnp.where(lam > 1e4, 0.0, dx_last))
        dx = jnp.where(first, jnp.inf, dx)
        lam_next = jnp.where(better, lam * 0.3, lam * 10.0)
        return (
            keep(new, x),
            jnp.where(first, lam, lam_next),
            keep(c_new, cost),
            dx,
            keep(r_new, r),
            keep(jac_new, jac),
        ), None

    n_rows = jax.eval_shape(resid, x0).shape[0]
    init = (
        x0,
        jnp.asarray(1e-3, x0.dtype),
        jnp.asarray(jnp.inf, x0.dtype),
        jnp.asarray(jnp.inf, x0.dtype),
        jnp.zeros((n_rows,), x0.dtype),
        jnp.zeros((n_rows, n), x0.dtype),
    )
    firsts = jnp.arange(iterations + 1) == 0
    (x, lam, cost, dx, _, _), _ = jax.lax.scan(body, init, firsts)
    ok = jnp.isfinite(cost) & (dx < tol)
    return x, cost, ok


@eqx.filter_jit
def _fit_all(spec, cyc, meas, x0, ref, weight, iterations, tol):
    axes = ClosedCycle(
        theta=None,
        volume=None,
        dvolume=None,
        wall_area=None,
        motored_ratio=None,
        mass=0,
        residual=0,
        omega=0,
        intake_pressure=0,
        intake_temperature=0,
        twist=0,
        substeps=cyc.substeps,
        speed=None if cyc.speed is None else 0,
        twist_rate=None if cyc.twist_rate is None else 0,
        dvolume_rate=None,
        piston_speed=0,
    )
    fn = lambda c, m, x, r: _lm_trace(spec, c, m, x, r, weight, iterations, tol)
    return jax.vmap(fn, in_axes=(axes, 0, 0, 0))(cyc, meas, x0, ref)


def identify_wiebe(
    spec,
    data,
    *,
    source="pressure",
    noise_pa=1e3,
    iterations=8,
    tol=2e-3,
    substeps=2,
    ops=None,
    chunk=4096,
    twist_rad="crank",
    window_start_deg=-70.0,
    **speed_options,
):
    """Fit start, duration, m and released energy (and the double Wiebe's premixed split) per
    cycle and cylinder.

    **Arguments:**
    - `spec`: the engine spec (gas, heat transfer, geometry; for `source="speed"` also the
      crank train, ideally from `identify_crank`).
    - `data`: a `je.io.Dataset`, a `je.SimResult` or a batch of them: `pressure` [..., n_cycles,
      n_cyl, n] on each cylinder's own axis and `crank_angle_deg`; `trapped_mass`,
      `residual_fraction`, `cycle_duration_s` and the flywheel speed `omega` [..., n_cycles, n]
      (wall heat per radian, as the simulator) are used when present; Woschni's piston speed
      comes from the operating points' set speed when `ops` are known.
    - `source`: "pressure" (this function), or "speed" (`identify_wiebe_from_speed`: crank speed
      only, through the coupled model; `speed_options` go there).
    - `noise_pa`: pressure noise (scales the residual); `iterations`: LM iterations; `tol`:
      convergence on the last step (deg; relative for the rest); `substeps`: Heun steps per
      sample; `chunk`: traces per compiled batch; `window_start_deg`: where the fitted window
      starts (deg, after IVC; None: at IVC); it ends at EVO. The pressure there is fitted.
    - `twist_rad`: the throws' torsional twist against the pressure's (flywheel) axis, which
      moves each throw's volume curve (cylinder 1's throw leads the flywheel by up to ~0.17 deg
      on dmb-i4 during combustion; taken as rigid, it biases the start by up to ~0.55 deg).
      "crank" (default): estimated from the record itself, the measured pressures of all
      cylinders driving `spec.crank` (ideally from `identify_crank`) with the flywheel's
      measured motion `omega` imposed (`fit.crank.twist`); "quasi_static": the same without
      the masses' own dynamics; an array: given, on each cylinder's own axis (rad, broadcast
      to `pressure`); None: rigid throws (also what "crank" falls back to without `omega`).
      Its angle derivative gives the throw's own speed (dV/dphi and the burn rate scale).
      Start, duration and MFB are on the pressure's axis, as `je.simulate`'s Wiebe laws.

    **Returns:** a `WiebeFit` with leading axes [n_ops, n_cycles, n_cyl].

    !!! example
        ```python
        import jax, jaxengine as je, fit
        spec = je.presets.get("dmb-i4")
        res = je.simulate(spec, je.OperatingPoint(speed_rpm=2000.0), n_cycles=5,
                          key=jax.random.key(0))
        w = fit.identify_wiebe(spec, res)
        w.mfb50_deg.shape, w.wiebe.start_deg.shape      # (1, 5, 4) each
        ```
    """
    if source == "speed":
        return identify_wiebe_from_speed(
            spec, data, ops=ops, iterations=iterations, **speed_options
        )
    if source != "pressure":
        raise ValueError(f"source must be 'pressure' or 'speed', got {source!r}")
    if speed_options:
        raise TypeError(f"unexpected options {sorted(speed_options)} for source='pressure'")
    case = pressure_cases(
        spec,
        data,
        substeps=substeps,
        ops=ops,
        twist_rad=twist_rad,
        window_start_deg=window_start_deg,
    )
    x0, ref, _ = initial_guess(spec, case)
    n_par = 6 if spec.combustion.kind == "ci" else 5
    x0 = jnp.asarray(x0[:, :n_par])
    ref = jnp.asarray(ref)
    n = x0.shape[0]
    xs, costs, oks = [], [], []
    weight = 1.0 / float(noise_pa)
    for s in range(0, n, chunk):
        sl = slice(s, min(s + chunk, n))
        pad = chunk - (sl.stop - sl.start) if n > chunk else 0
        take = lambda a: jnp.concatenate([a[sl], jnp.repeat(a[sl][-1:], pad, 0)]) if pad else a[sl]
        cyc = jax.tree_util.tree_map(
            lambda a: take(a) if eqx.is_array(a) and a.ndim >= 1 and a.shape[0] == n else a,
            case["cyc"],
        )
        x, c, ok = _fit_all(
            spec, cyc, take(case["meas"]), take(x0), take(ref), weight, int(iterations), float(tol)
        )
        m = sl.stop - sl.start
        xs.append(x[:m])
        costs.append(c[:m])
        oks.append(ok[:m])
    x = jnp.concatenate(xs)
    cost = jnp.concatenate(costs)
    ok = jnp.concatenate(oks)
    prm, p0 = jax.vmap(unpack_parameters)(x, ref)
    lead = case["lead"]
    shape = lambda a: jnp.reshape(a, lead)
    w = je.Wiebe(
        start_deg=shape(prm[:, 0]),
        duration_deg=shape(prm[:, 1]),
        m=shape(prm[:, 2]),
        energy_j=shape(prm[:, 3]),
        premixed_fraction=shape(prm[:, 4]),
        premixed_duration_deg=spec.combustion.premixed_duration_deg * jnp.ones(lead),
        premixed_m=spec.combustion.premixed_m * jnp.ones(lead),
    )
    n_samp = case["meas"].shape[1]
    rms = shape(jnp.sqrt(cost / n_samp) / weight)
    return WiebeFit(
        wiebe=w,
        mfb10_deg=fraction_angle(spec, w, 0.1),
        mfb50_deg=fraction_angle(spec, w, 0.5),
        mfb90_deg=fraction_angle(spec, w, 0.9),
        ivc_pressure_pa=shape(p0),
        rms_pa=rms,
        converged=shape(ok),
        iterations=int(iterations),
        twist=case["twist"],
    )
