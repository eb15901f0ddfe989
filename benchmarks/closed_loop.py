"""Closed-loop spark control on MFB50, tuned by gradient descent through the simulator.

    python benchmarks/closed_loop.py [--quick]   # -> benchmarks/results/closed_loop.json, .png

dmb-i4 at 1 deg steps. The open-loop spark map is calibrated as on a bench (MFB50 8 deg at the
nominal fuel, 308 K intake and a stoichiometric injector; `je.control.calibrate_spark_map`).
Controllers: that map alone; a hand-tuned integral loop (IMC for the plant MFB50 = -spark +
disturbance with one cycle of delay, closed-loop time constant 5 cycles: ki = 1 - e^(-1/5),
kp = 0); the same with the paper's 14-cycle averaging; the gains tuned by `fit.control.tune_pi`
on the five training transients (ideal sensor), starting from kp 0.05, ki 0.3 and a filter
constant of 0.5 (inside the sigmoid's range: at 1 its gradient vanishes); and MBT
seeking on a longer run (on the cylinder-pressure sensor, whose work estimate is the p dV of the
window; the synthetic torque has no such scale: its mean over a cycle is zero). Sensors: ideal
(the true MFB50), cylinder pressure (R&W), and the virtual one: LOLIMOT on in-loop synthetic
torque from the flywheel speed (`estimators.loop_mfb50_sensor`), trained on a Latin-hypercube
map of steady points (seed 1, spark, mixture and intake temperature spread), never on a
transient. Every loop figure is on the five held-out transients
(`fit.control.held_out_transients`, seed 101), scored from 15 cycles after the change ends;
"transient" columns score the change itself.
"""

import argparse
import json
import math
import os
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import estimators
import fit
import jaxengine as je
from fit.control import held_out_transients, stack, training_transients


HERE = Path(__file__).resolve().parent
TARGET = 8.0
# The tuning's weight on the squared spark change: the target asks for no more spark activity
# than the hand-tuned loop, so effort weighs as much as tracking.
EFFORT_WEIGHT = 1.0


def run_set(spec, ctrl, transients, observe, seed):
    sched, burn = stack(transients)
    keys = jax.random.split(jax.random.key(seed), len(transients))
    go = eqx.filter_jit(fit.control.run_transients)
    return jax.device_get(go(spec, ctrl, sched, burn, keys, observe=observe))


def scores(batch, transients):
    out = []
    for i, t in enumerate(transients):
        r = jax.tree_util.tree_map(lambda x: x[i], batch)
        s = je.control.loop_scores(r, settle_from=t.settle_from)
        change = je.control.trailing_mean(r.mfb50_true, 14)[5 : t.settle_from] - TARGET
        s["transient_mfb50_mean_rms_deg"] = float(np.sqrt(np.nanmean(change**2)))
        out.append({"transient": t.name, **s, "result": int(r.result)})
    pooled = {k: float(np.mean([o[k] for o in out])) for k in out[0] if k != "transient"}
    for k in ("mfb50_rms_deg", "mfb50_mean_rms_deg", "transient_mfb50_mean_rms_deg"):
        pooled[k] = float(np.sqrt(np.mean([o[k] ** 2 for o in out])))
    return {"pooled": pooled, "per_transient": out}


def train_loop_sensor(spec, quick):
    """The in-loop MFB50 sensor, trained on steady simulated points; its held-out error."""
    sensor = estimators.loop_mfb50_sensor(spec)
    sim = jax.jit(jax.vmap(lambda o, k: je.simulate(spec, o, n_cycles=10, key=k, step_deg=1.0)))

    def design(n, seed):
        op = je.maps.latin_hypercube(
            n,
            key=jax.random.key(seed),
            speed_rpm=(1400.0, 3100.0),
            intake_pressure_bar=(0.35, 1.0),
            spark_advance_deg=(5.0, 50.0),
            intake_temperature_k=(285.0, 350.0),
            afr=(13.4, 16.2),
        )
        res = sim(op, jax.random.split(jax.random.key(seed), n))
        return estimators.loop_training_set(sensor, res, np.asarray(op.intake_pressure_bar))

    t0 = time.perf_counter()
    x, y = design(48 if quick else 160, 1)
    xt, yt = design(16 if quick else 40, 2)
    span = x.max(0) - x.min(0)
    model, _ = fit.lolimot(
        x, y, n_models=8, input_range=(x.min(0) - 0.05 * span, x.max(0) + 0.05 * span)
    )
    sensor = eqx.tree_at(lambda s: s.model, sensor, model, is_leaf=lambda v: v is None)
    err = np.asarray(model(xt)) - yt
    stats = {
        "seconds": time.perf_counter() - t0,
        "train_events": int(y.size),
        "test_events": int(yt.size),
        "rms_deg": float(np.sqrt(np.mean(err**2))),
        "p95_abs_deg": float(np.percentile(np.abs(err), 95)),
        "label_std_deg": float(np.std(yt)),
        "out_of_region_share": float(np.mean(np.asarray(model.out_of_region(xt)))),
        "n_models": 8,
    }
    return sensor, stats


def per_cycle_cost(spec, ctrl, sensors, transients):
    """Sensor + controller time per cycle: one jitted call per cycle (what a host loop pays,
    dispatch included), and a scan of 1000 cycles (the compiled path an ECU port would run)."""
    b = run_set(spec, ctrl, transients[:1], sensors["ideal"], seed=5)
    r = jax.tree_util.tree_map(lambda x: x[0], b)
    n_out = r.sim.omega.shape[-1]
    p = jnp.asarray(r.sim.pressure[1])  # own axes [n_cyl, S]
    win = np.arange(-90.0, 131.0, 1.0)
    idx = (win + 360).astype(int)
    signals = je.control.CycleSignals(
        window_deg=win,
        pressure=p[:, idx],
        wiebe=jax.tree_util.tree_map(lambda x: x[1], r.sim.wiebe),
        lag=jnp.array([0, 1, 0, 1]),
        omega=jnp.asarray(np.concatenate([r.sim.omega[0], r.sim.omega[1]])),
        crank_angle_deg=-1080.0 + np.arange(2 * n_out),
        speed_rpm=jnp.asarray(2000.0),
        intake_pressure_bar=jnp.asarray(0.6),
    )
    _, state = ctrl.init(je.OperatingPoint(), spec.n_cylinders)
    out = {}
    for name, obs in sensors.items():
        step = jax.jit(lambda s, st, obs=obs: ctrl.step(obs(s), st))
        jax.block_until_ready(step(signals, state))
        t0 = time.perf_counter()
        for _ in range(200):
            jax.block_until_ready(step(signals, state)[0])
        single = (time.perf_counter() - t0) / 200

        # 1000 different cycles (scaled copies), so nothing is hoisted out of the scan
        scale = 1.0 + 1e-4 * jnp.arange(1000.0)
        many = signals._replace(
            pressure=signals.pressure[None] * scale[:, None, None],
            omega=signals.omega[None] * scale[:, None],
        )

        @jax.jit
        def scan(st, obs=obs):
            body = lambda c, x: (
                ctrl.step(obs(signals._replace(pressure=x[0], omega=x[1])), c)[1],
                None,
            )
            return jax.lax.scan(body, st, (many.pressure, many.omega))[0]

        jax.block_until_ready(scan(state))
        t0 = time.perf_counter()
        jax.block_until_ready(scan(state))
        out[name] = {
            "single_call_us": 1e6 * single,
            "in_scan_us": 1e6 * (time.perf_counter() - t0) / 1000,
        }
    return out


def gradient_cost(spec, ctrl, n_cycles, adjoint="recompute"):
    """Wall time of the loop's forward pass and of jax.grad of its tracking cost (kp, ki), with
    the solver's `adjoint` (`je.LinearlyImplicitTrapezoid`)."""
    solver = je.LinearlyImplicitTrapezoid(adjoint=adjoint)
    op = je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.6)
    burn = np.where(np.arange(n_cycles) < n_cycles // 2, 1.0, 1.2)

    def cost(gains):
        c = eqx.tree_at(lambda q: (q.kp, q.ki), ctrl, (gains[0], gains[1]))
        r = je.simulate_closed_loop(
            spec,
            op,
            c,
            n_cycles=n_cycles,
            key=jax.random.key(0),
            burn_rate_factor=burn,
            solver=solver,
        )
        return fit.control.loop_cost(r)

    gains = jnp.array([float(ctrl.kp), float(ctrl.ki)])
    fwd, grad = jax.jit(cost), jax.jit(jax.grad(cost))
    t0 = time.perf_counter()
    jax.block_until_ready(fwd(gains))
    fwd_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(grad(gains))
    grad_compile = time.perf_counter() - t0
    runs_f, runs_g = [], []
    for _ in range(2):
        t0 = time.perf_counter()
        jax.block_until_ready(fwd(gains))
        runs_f.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        jax.block_until_ready(grad(gains))
        runs_g.append(time.perf_counter() - t0)
    return {
        "cycles": n_cycles,
        "forward_s": min(runs_f),
        "gradient_s": min(runs_g),
        "ratio": min(runs_g) / min(runs_f),
        "forward_compile_s": fwd_compile,
        "gradient_compile_s": grad_compile,
    }


def mbt_run(spec, smap, tuned, observe, quick):
    """A longer run where a faster fuel moves the best spark: map, tuned PI, MBT seeking."""
    n = 60 if quick else 150
    t = fit.control.transient(
        "faster fuel, long", n_cycles=n, onset=10, ramp=1, burn_rate_factor=(1.0, 1.35)
    )
    out = {}
    for name, ctrl in {
        "open_loop_map": je.control.OpenLoopMap(smap),
        "gradient_tuned_pi": tuned,
        "mbt_seeking": je.control.MBTSeeking(smap),
    }.items():
        b = run_set(spec, ctrl, [t], observe, seed=202)
        r = jax.tree_util.tree_map(lambda x: x[0], b)
        late = slice(n // 2, None)
        out[name] = {
            "efficiency_late": float(np.nanmean(np.asarray(r.indicated_efficiency)[late])),
            "mfb50_late_deg": float(np.nanmean(np.asarray(r.mfb50_true)[late])),
            "spark_late_deg": float(np.mean(np.asarray(r.spark_advance_deg)[late])),
        }
    return {"cycles": n, "burn_rate_factor": 1.35, **out}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--keep-timings",
        action="store_true",
        help="take the per-cycle cost and gradient sections from the existing JSON",
    )
    ap.add_argument(
        "--rerun",
        default=None,
        help="comma list of cost,gradient: rerun those sections with the saved map, gains and "
        "sensor of the last full run, the rest of its JSON kept",
    )
    args = ap.parse_args()
    spec = je.presets.get("dmb-i4")
    if args.rerun:
        return rerun(spec, args.rerun.split(","))
    earlier = HERE / "results" / ("closed_loop_quick.json" if args.quick else "closed_loop.json")
    kept = json.loads(earlier.read_text()) if args.keep_timings else {}
    out = {
        "engine": "dmb-i4",
        "step_deg": 1.0,
        "target_mfb50_deg": TARGET,
        "quick": args.quick,
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "load_average_start": os.getloadavg()[0],
    }
    t0 = time.perf_counter()
    smap = je.control.calibrate_spark_map(
        spec,
        [1500.0, 2000.0, 2500.0, 3000.0],
        [0.4, 0.6, 0.8, 1.0],
        target_mfb50_deg=TARGET,
        key=jax.random.key(1),
        n_cycles=8 if args.quick else 16,
    )
    out["spark_map"] = {
        "seconds": time.perf_counter() - t0,
        "spark_deg": np.asarray(smap.spark_deg).round(2).tolist(),
    }
    n_cycles = 30 if args.quick else 40
    train, held = training_transients(n_cycles), held_out_transients(n_cycles)
    ki_imc = 1.0 - math.exp(-1.0 / 5.0)
    hand = je.control.MFB50PI(smap, kp=0.0, ki=ki_imc, target_mfb50_deg=TARGET)
    hand14 = je.control.MFB50PI(smap, kp=0.0, ki=ki_imc, target_mfb50_deg=TARGET, average_cycles=14)
    ideal = je.control.ideal_sensor(spec)
    t0 = time.perf_counter()
    tuned, history = fit.control.tune_pi(
        spec,
        je.control.MFB50PI(smap, kp=0.05, ki=0.3, target_mfb50_deg=TARGET, filter_constant=0.5),
        train,
        key=jax.random.key(7),
        steps=4 if args.quick else 10,
        observe=ideal,
        cost_options={"effort_weight": EFFORT_WEIGHT},
        progress=lambda i, c: print(f"tune step {i}: cost {c:.3f}", flush=True),
    )
    out["tuning"] = {
        "seconds": time.perf_counter() - t0,
        "history": history,
        "transients": [t.name for t in train],
    }
    virtual, out["virtual_sensor"] = train_loop_sensor(spec, args.quick)
    print("virtual sensor", out["virtual_sensor"], flush=True)
    estimators.save_loop_mfb50(HERE / "results" / "closed_loop_mfb50.eqx", virtual, spec)
    sensors = {"ideal": ideal, "pressure": je.control.pressure_sensor(spec), "virtual": virtual}
    controllers = {
        "open_loop_map": je.control.OpenLoopMap(smap),
        "hand_tuned_pi": hand,
        "hand_tuned_pi_ma14": hand14,
        "gradient_tuned_pi": tuned,
    }
    results, batches = {}, {}
    for sname, obs in sensors.items():
        for cname, ctrl in controllers.items():
            if sname != "ideal" and cname in ("open_loop_map", "hand_tuned_pi_ma14"):
                continue
            b = run_set(spec, ctrl, held, obs, seed=101)
            batches[(sname, cname)] = b
            results[f"{cname}/{sname}"] = scores(b, held)
            print(cname, sname, results[f"{cname}/{sname}"]["pooled"], flush=True)
    out["held_out"] = results
    out["held_out_transients"] = [t.name for t in held]
    stem = "closed_loop_quick" if args.quick else "closed_loop"
    path_json = HERE / "results" / f"{stem}.json"
    save = lambda: path_json.write_text(json.dumps(out, indent=1))
    figure(batches, held, HERE / "results" / f"{stem}.png")
    save()  # the loop figures are kept if a later section fails
    out["mbt_moved"] = mbt_run(spec, smap, tuned, sensors["pressure"], args.quick)
    print("mbt", out["mbt_moved"], flush=True)
    if args.keep_timings:  # the timings of the last run (its gains do not enter them)
        for k in ("per_cycle_cost", "gradient", "gradient_packed", "rerun"):
            out[k] = kept[k]
        out["timings_kept_from_an_earlier_run"] = True
        out["load_average_end"] = os.getloadavg()[0]
        save()
        return
    out["per_cycle_cost"] = per_cycle_cost(spec, tuned, sensors, held)
    print("cost", out["per_cycle_cost"], flush=True)
    out["gradient"] = gradient_cost(spec, tuned, 100 if args.quick else 500)
    out["gradient_packed"] = gradient_cost(spec, tuned, 100 if args.quick else 500, "packed")
    print("gradient", out["gradient"], flush=True)
    out["load_average_end"] = os.getloadavg()[0]
    save()


def rerun(spec, sections):
    """Sections of the last full run again, from its saved spark map, tuned gains and sensor."""
    path = HERE / "results" / "closed_loop.json"
    out = json.loads(path.read_text())
    grid = jnp.array([1500.0, 2000.0, 2500.0, 3000.0]), jnp.array([0.4, 0.6, 0.8, 1.0])
    smap = je.control.SparkMap(*grid, jnp.asarray(out["spark_map"]["spark_deg"]))
    best = min(out["tuning"]["history"], key=lambda h: h["cost"])
    tuned = je.control.MFB50PI(
        smap,
        kp=best["kp"],
        ki=best["ki"],
        target_mfb50_deg=TARGET,
        filter_constant=best["filter_constant"],
    )
    virtual = estimators.load_loop_mfb50(HERE / "results" / "closed_loop_mfb50.eqx", spec)
    sensors = {
        "ideal": je.control.ideal_sensor(spec),
        "pressure": je.control.pressure_sensor(spec),
        "virtual": virtual,
    }
    out["rerun"] = {"sections": sections, "load_average_start": os.getloadavg()[0]}
    if "cost" in sections:
        out["per_cycle_cost"] = per_cycle_cost(spec, tuned, sensors, held_out_transients(40))
        print("cost", out["per_cycle_cost"], flush=True)
    if "gradient" in sections:
        out["gradient"] = gradient_cost(spec, tuned, 500)
        out["gradient_packed"] = gradient_cost(spec, tuned, 500, adjoint="packed")
        print("gradient", out["gradient"], out["gradient_packed"], flush=True)
    out["rerun"]["load_average_end"] = os.getloadavg()[0]
    path.write_text(json.dumps(out, indent=1))


def figure(batches, held, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    i = [t.name for t in held].index("ethanol blend at low load")
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for (sname, cname), label in {
        ("ideal", "open_loop_map"): "open-loop map",
        ("ideal", "gradient_tuned_pi"): "tuned PI, ideal sensor",
        ("pressure", "gradient_tuned_pi"): "tuned PI, cylinder-pressure sensor (R&W)",
        ("virtual", "gradient_tuned_pi"): "tuned PI, virtual sensor (LOLIMOT, flywheel speed)",
    }.items():
        r = jax.tree_util.tree_map(lambda x: x[i], batches[(sname, cname)])
        k = np.arange(r.mfb50_true.shape[0])
        ax[0].plot(k, je.control.trailing_mean(r.mfb50_true, 14)[:, 0], label=label)
        ax[1].plot(k, np.asarray(r.spark_advance_deg)[:, 0], label=label)
        ax[2].plot(k, 100 * np.asarray(r.indicated_efficiency).mean(1), label=label)
    ax[0].axhline(TARGET, color="k", lw=0.8, ls="--")
    ax[0].set_ylabel("true MFB50, cyl. 1,\n14-cycle mean (deg)")
    ax[1].set_ylabel("spark advance,\ncyl. 1 (deg)")
    ax[2].set_ylabel("indicated efficiency,\nmean of cyl. (%)")
    ax[2].set_xlabel("cycle")
    ax[0].legend(fontsize=8)
    ax[0].set_title("Held-out transient: ethanol blend at 1800 rpm, 0.5 bar (burn 35 % faster)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
