"""Fit speed: forward- vs reverse-mode derivatives, and the crank and Wiebe fits before/after.

Three measurements, float64, on reduced versions of the fits' own benchmark configurations:

1. `je.simulate` (dmb-i4, 2 operating points x 1 cycle): d(loss)/d(n crank log-multipliers) by
   forward mode (`fit.training.gradient_mode.value_and_grad(mode="forward")`, n = 1, 2, 4, 8, 16
   tangents) and by reverse mode, each as a ratio to the forward pass: the basis of
   `FORWARD_MAX_PARAMS`.
2. Per fit, the derivative its iterations need against its own forward pass: the crank fit's
   block forward-mode linearisation and its reverse-mode gradient; the Wiebe-from-pressure
   trace Jacobian (5 tangents) and the reverse-mode gradient of its squared residual.
3. End to end (a first call, compile included, then repeat calls), the fits as of commit
   `BEFORE` (crank) or `WIEBE_BEFORE` (the Wiebe fits; the code loaded from git) against the
   current ones, in alternating rounds so that the shared machine's load drift hits both; the
   max difference in the fitted parameters.
   Crank: one operating point (1500 rpm) x 2 cycles at 0.5 deg (fit_crank.py: two points), 30
   Levenberg-Marquardt steps (there: up to 100), and the optax path (L-BFGS, 40 steps,
   `gradient="reverse"`), each as of `BEFORE` (fit/crank and fit/training/loop.py from git)
   against the current code. Wiebe from pressure: 60 engine cycles x 4
   cylinders (fit_wiebe_pressure.py: 1,000 cycles, float32). Wiebe from speed: 2 of the 8
   operating points x 3 cycles, 6 iterations (fit_wiebe_speed.py: all 8).

Writes benchmarks/results/fit_speed.json (the machine's load average beside the timings).

    python benchmarks/fit_speed.py
"""

import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import jax


jax.config.update("jax_enable_x64", True)
import equinox as eqx
import jax.numpy as jnp
import numpy as np

import fit
import jaxengine as je
from fit.training.gradient_mode import FORWARD_MAX_PARAMS, value_and_grad


# the crank fit before its own Levenberg-Marquardt loop (a Jacobian only at accepted steps, one
# linearisation program for the scaling, the steps and the report) and before `fit.train`'s
# module-level compiled step (the optax path recompiled its step on every call)
BEFORE = "14fc8ac"
# the Wiebe fits before the module-level compiled LM programs (tables as arguments)
WIEBE_BEFORE = "03b3584"
RESULT = "benchmarks/results/fit_speed.json"
ROUNDS = 2
WIEBE_ROUNDS = 3  # a first call and two repeat calls (their median)
CRANK_ROUNDS = 3


def old_module(name, path, replace=(), commit=BEFORE):
    """The module at `path` as of `commit`, imported as `name`."""
    src = subprocess.run(
        ["git", "show", f"{commit}:{path}"], check=True, capture_output=True, text=True
    ).stdout
    for a, b in replace:
        src = src.replace(a, b)
    fd, tmp = tempfile.mkstemp(suffix=".py")
    with os.fdopen(fd, "w") as fh:
        fh.write(src)
    spec = importlib.util.spec_from_file_location(name, tmp)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def timed(fn, *a, **k):
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*a, **k))
    return time.perf_counter() - t, out


def median_times(fns, rounds=3):
    """Alternating rounds of already-compiled callables; medians (s)."""
    times = {k: [] for k in fns}
    for _ in range(rounds):
        for k, f in fns.items():
            times[k].append(timed(f)[0])
    return {k: float(np.median(v)) for k, v in times.items()}


def simulate_ratios():
    spec = je.presets.get("dmb-i4")
    ops = je.OperatingPoint(
        speed_rpm=jnp.array([1500.0, 3500.0]), intake_pressure_bar=jnp.array([0.9, 0.7])
    )
    keys = jax.random.split(jax.random.key(0), 2)
    c = spec.crank

    def loss(p):
        n = p.shape[0]
        f = jnp.exp(jnp.concatenate([p, jnp.zeros(16 - n)]))
        s = eqx.tree_at(
            lambda t: (t.crank.inertia, t.crank.stiffness, t.crank.damping),
            spec,
            (c.inertia * f[:6], c.stiffness * f[6:11], c.damping * f[11:]),
        )
        res = jax.vmap(lambda o, k: je.simulate(s, o, n_cycles=1, key=k))(ops, keys)
        return jnp.mean(res.imep_pa) / 1e5 + jnp.mean(res.omega**2) / 1e4

    counts = (1, 2, 4, 8, 16)
    p = {n: 0.01 * jnp.arange(1.0, n + 1.0) for n in counts}
    fns = {"forward_pass": jax.jit(lambda: loss(p[16]))}
    fns["reverse"] = jax.jit(lambda: value_and_grad(loss, "reverse")(p[16]))
    for n in counts:
        fns[f"forward_{n}"] = jax.jit(lambda n=n: value_and_grad(loss, "forward")(p[n]))
    compile_s = {k: timed(f)[0] for k, f in fns.items()}
    t = median_times(fns)
    g_fwd = fns["forward_16"]()[1]
    g_rev = fns["reverse"]()[1]
    return {
        "case": "dmb-i4, 2 operating points x 1 cycle, d(loss)/d(crank log-multipliers)",
        "forward_pass_s": t["forward_pass"],
        "reverse_over_forward_pass": t["reverse"] / t["forward_pass"],
        "forward_mode_over_forward_pass": {
            str(n): t[f"forward_{n}"] / t["forward_pass"] for n in counts
        },
        "first_call_s": compile_s,
        "max_rel_diff_forward_vs_reverse": float(
            jnp.max(jnp.abs(g_fwd - g_rev)) / jnp.max(jnp.abs(g_rev))
        ),
        "forward_max_params": FORWARD_MAX_PARAMS,
    }


def crank_data():
    bench = sys.modules["benchmarks_fit_crank"]  # benchmarks/fit_crank.py, loaded by main
    perturbed, simulate = bench.perturbed, bench.simulate

    truth = je.presets.get("dmb-i4")
    ops = je.OperatingPoint(
        speed_rpm=jnp.array([1500.0]),
        intake_pressure_bar=jnp.array([0.9]),
        spark_advance_deg=jnp.array([20.0]),
    )
    res = simulate(truth, ops, 2, seed=1)
    return truth, perturbed(truth, 7), ops, res


def crank_ratios(start, ops, res):
    import math

    from fit.crank.cases import crank_cases
    from fit.crank.problem import CrankProblem

    cases, init = crank_cases(start, res, ops=ops)
    c = start.crank
    n = c.n_masses
    log0 = jnp.log(jnp.concatenate([c.inertia, c.stiffness, c.damping]))
    prob = CrankProblem(start, log0, math.log(20.0), init["masses"])
    load = jnp.asarray(init["load"], float)
    y = {
        "z": 0.01 * jnp.ones(3 * n - 2),
        "twist": jnp.zeros((1, n)),
        "domega": jnp.zeros((1, n)),
        "load": load,
        "friction": jnp.zeros_like(load),
    }
    args = (cases, jnp.asarray(init["omega"], float))
    sq = lambda r: jnp.sum(r**2)
    fns = {
        "forward_pass": eqx.filter_jit(lambda: prob.residual_plain(y, args)),
        "block_linearisation": eqx.filter_jit(lambda: prob.block_linearisation(y, args)),
        "reverse_gradient": eqx.filter_jit(
            lambda: jax.value_and_grad(lambda q: sq(prob.residual_plain(q, args)))(y)
        ),
        "forward_gradient": eqx.filter_jit(
            lambda: jax.value_and_grad(lambda q: sq(prob.residual(q, args)))(y)
        ),
    }
    for f in fns.values():
        timed(f)
    t = median_times(fns)
    tangents = 3 * n - 2 + 2 * n + 2 * int(load.shape[-1])
    return {
        "parameters_train": 3 * n - 2,
        "tangents_per_operating_point": tangents,
        "forward_pass_s": t["forward_pass"],
        "block_linearisation_over_forward_pass": t["block_linearisation"] / t["forward_pass"],
        "reverse_gradient_over_forward_pass": t["reverse_gradient"] / t["forward_pass"],
        "forward_gradient_over_forward_pass": t["forward_gradient"] / t["forward_pass"],
    }


def crank_fits(start, ops, res, truth):
    del truth
    old_module("_before_crank_problem", "fit/crank/problem.py")
    old_module("_before_train_loop", "fit/training/loop.py")
    to_old = [
        ("from fit.crank.problem import", "from _before_crank_problem import"),
        ("from fit.crank.report import", "from _before_crank_report import"),
        ("from fit.training.loop import", "from _before_train_loop import"),
    ]
    old_module("_before_crank_report", "fit/crank/report.py", replace=to_old)
    old = old_module("_before_crank_identification", "fit/crank/identification.py", replace=to_old)
    optax_kw = dict(method="optax", steps=40, gradient="reverse")
    runs = {
        "lm_before": lambda: old.identify_crank(start, res, ops=ops, max_steps=30),
        "lm_after": lambda: fit.identify_crank(start, res, ops=ops, max_steps=30),
        "optax_before": lambda: old.identify_crank(start, res, ops=ops, **optax_kw),
        "optax_after": lambda: fit.identify_crank(start, res, ops=ops, **optax_kw),
    }
    out = _rounds(
        runs, lambda out: np.asarray(out[1].values), pairs=_CRANK_PAIRS, rounds=CRANK_ROUNDS
    )
    return {"before_commit": BEFORE, **out}


_CRANK_PAIRS = {"lm": ("lm_before", "lm_after"), "optax": ("optax_before", "optax_after")}


def _rounds(runs, values, pairs, rounds=ROUNDS):
    """`rounds` alternating rounds of every run (the first a first call, compile included, the
    later ones repeat calls); per pair the wall times, the speed-ups and the max relative
    difference of the values."""
    wall = {k: [] for k in runs}
    vals = {}
    load = []
    for _ in range(rounds):
        for k, f in runs.items():
            dt, out = timed(f)
            wall[k].append(dt)
            vals[k] = values(out)
            load.append(os.getloadavg()[0])
            print(f"  {k}: {dt:.1f} s", flush=True)
    out = {"load_average_1min": [float(min(load)), float(max(load))]}
    for name, (a, b) in pairs.items():
        diff = np.abs(vals[b] - vals[a]) / np.maximum(np.abs(vals[a]), 1e-300)
        out[name] = {
            f"{a}_s": wall[a],
            f"{b}_s": wall[b],
            # round 1 is a first call (compile included), later rounds repeat calls
            "speedup_first_call": wall[a][0] / wall[b][0],
            "speedup_repeat_call": float(np.median(wall[a][1:]) / np.median(wall[b][1:])),
            "max_rel_diff_fitted": float(np.max(diff)),
        }
    return out


def wiebe_pressure():
    from fit.wiebe.cases import initial_guess, pressure_cases

    spec = je.presets.get("dmb-i4")
    rng = np.random.default_rng(0)
    n = 12
    ops = je.OperatingPoint(
        speed_rpm=jnp.asarray(rng.uniform(1500, 4500, n)),
        intake_pressure_bar=jnp.asarray(rng.uniform(0.5, 1.0, n)),
        spark_advance_deg=jnp.asarray(rng.uniform(15, 35, n)),
    )
    keys = jax.random.split(jax.random.key(0), n)
    res = jax.vmap(lambda o, k: je.simulate(spec, o, n_cycles=5, key=k))(ops, keys)
    old = old_module("_before_from_pressure", "fit/wiebe/from_pressure.py", commit=WIEBE_BEFORE)
    new = sys.modules["fit.wiebe.from_pressure"]
    # the derivative against the forward pass, per trace, vmapped over all traces
    case = pressure_cases(spec, res, substeps=2, twist_rad="crank", window_start_deg=-70.0)
    x0, ref, _ = initial_guess(spec, case)
    x0, ref = jnp.asarray(x0[:, :5]), jnp.asarray(ref)
    from jaxengine.reduced.closed_cycle import pressure_trace

    def resid(cyc, meas, x, r):
        prm, p0 = new.unpack_parameters(x, r)
        return (pressure_trace(spec, cyc, prm, p0) - meas) * 1e-3

    axes = _trace_axes(case["cyc"])
    over = lambda f: eqx.filter_jit(
        lambda: jax.vmap(f, in_axes=(axes, 0, 0, 0))(case["cyc"], case["meas"], x0, ref)
    )
    fns = {
        "forward_pass": over(resid),
        "jacobian_forward": over(lambda c, m, x, r: jax.jacfwd(lambda v: resid(c, m, v, r))(x)),
        "gradient_reverse": over(
            lambda c, m, x, r: jax.grad(lambda v: jnp.sum(resid(c, m, v, r) ** 2))(x)
        ),
    }
    for f in fns.values():
        timed(f)
    t = median_times(fns)
    ratios = {
        "parameters_per_trace": 5,
        "traces": int(x0.shape[0]),
        "forward_pass_s": t["forward_pass"],
        "jacobian_forward_over_forward_pass": t["jacobian_forward"] / t["forward_pass"],
        "gradient_reverse_over_forward_pass": t["gradient_reverse"] / t["forward_pass"],
    }
    # the programs both paths share (heat release, throw twist, angle tables) compiled first,
    # so that each first call below counts its own fit's compile only
    jax.block_until_ready(fit.identify_wiebe(spec, res, iterations=1))
    runs = {
        "before": lambda: old.identify_wiebe(spec, res),
        "after": lambda: fit.identify_wiebe(spec, res),
    }
    fits = _rounds(runs, _wiebe_values, pairs={"fit": ("before", "after")}, rounds=WIEBE_ROUNDS)
    return {"n_engine_cycles": 5 * n, "before_commit": WIEBE_BEFORE, "derivatives": ratios, **fits}


def _trace_axes(cyc):
    n = cyc.mass.shape[0]
    return jax.tree_util.tree_map(
        lambda a: 0 if eqx.is_array(a) and a.ndim >= 1 and a.shape[0] == n else None,
        cyc,
    )


def _wiebe_values(w):
    w = getattr(w, "fit", w)
    return np.stack([np.asarray(w.wiebe.start_deg), np.asarray(w.wiebe.duration_deg)]).ravel()


def wiebe_speed(before_first=False):
    """The Wiebe-from-speed fit before/after. The path that runs first also compiles the eager
    operations both share (about 20 s at load 7 on 2 cores), which its first call counts:
    `before_first` says which goes first (the part "wiebe_speed_before_first" runs the old path
    first, "wiebe_speed" the current one)."""
    truth = je.presets.get("dmb-i4")
    path = "benchmarks/results/fit_crank_fitted.toml"
    spec = je.load_spec(path) if os.path.exists(path) else truth
    ops = je.OperatingPoint(
        speed_rpm=jnp.array([1500.0, 3000.0]),
        intake_pressure_bar=jnp.array([0.9, 0.5]),
        spark_advance_deg=jnp.array([20.0, 28.0]),
    )
    keys = jax.random.split(jax.random.key(11), 2)
    res = jax.vmap(lambda o, k: je.simulate(truth, o, n_cycles=3, key=k))(ops, keys)
    k1, k2 = jax.random.split(jax.random.key(12))
    noisy = eqx.tree_at(
        lambda r: (r.omega, r.encoder_omega),
        res,
        (
            res.omega + 0.02 * jax.random.normal(k1, res.omega.shape),
            res.encoder_omega + 0.02 * jax.random.normal(k2, res.encoder_omega.shape),
        ),
    )
    old = old_module("_before_from_speed", "fit/wiebe/from_speed.py", commit=WIEBE_BEFORE)
    new = sys.modules["fit.wiebe.from_speed"]
    kw = dict(ops=ops, noise_rad_s=0.02, iterations=6)
    runs = {
        "after": lambda: new.identify_wiebe_from_speed(spec, noisy, **kw),
        "before": lambda: old.identify_wiebe_from_speed(spec, noisy, **kw),
    }
    if before_first:
        runs = {"before": runs["before"], "after": runs["after"]}
    fits = _rounds(runs, _wiebe_values, pairs={"fit": ("before", "after")}, rounds=WIEBE_ROUNDS)
    n_l = spec.crank.n_masses
    return {
        "parameters_per_operating_point": 4 * 3 * 4 + 2 * n_l + 3,
        "before_commit": WIEBE_BEFORE,
        **fits,
    }


def main():
    path = "benchmarks/fit_crank.py"
    spec_ = importlib.util.spec_from_file_location("benchmarks_fit_crank", path)
    assert spec_ is not None and spec_.loader is not None
    mod = importlib.util.module_from_spec(spec_)
    sys.modules["benchmarks_fit_crank"] = mod
    spec_.loader.exec_module(mod)
    out = {
        "device": str(jax.devices()[0]),
        "jax": jax.__version__,
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "before_commit": BEFORE,
        "rounds": ROUNDS,
        "crank_rounds": CRANK_ROUNDS,
        "wiebe_rounds": WIEBE_ROUNDS,
    }
    start = time.perf_counter()
    parts = sys.argv[1:] or ["simulate", "crank", "wiebe_pressure", "wiebe_speed"]
    if os.path.exists(RESULT):
        with open(RESULT) as fh:
            out = {**json.load(fh), **out}
    for part in parts:
        print(f"--- {part}", flush=True)
        if part == "simulate":
            out["simulate_gradient"] = simulate_ratios()
        elif part == "crank":
            truth, start_spec, ops, res = crank_data()
            out["crank_derivatives"] = crank_ratios(start_spec, ops, res)
            out["crank_fit"] = crank_fits(start_spec, ops, res, truth)
        elif part == "wiebe_pressure":
            out["wiebe_pressure"] = wiebe_pressure()
        elif part == "wiebe_speed":
            out["wiebe_speed"] = wiebe_speed()
        elif part == "wiebe_speed_before_first":
            out["wiebe_speed_before_first"] = wiebe_speed(before_first=True)
        print(json.dumps({k: v for k, v in out.items() if isinstance(v, dict)}, indent=1))
        with open(RESULT, "w") as fh:
            json.dump(out, fh, indent=1)
    print(f"total {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
