"""Paper 001's TDNN protocol on simulated changfa-186f: 12 states, delays, Table 5, Figs 6/10/11.

    python benchmarks/tdnn_protocol.py            # full grid within --budget-min (default 40)
    python benchmarks/tdnn_protocol.py --quick    # CI-sized: 2 states, 3 s records, 3 delays

States: 1800 / 2400 / 3000 rpm x BMEP 0, 0.45, 1.83, 3.22 bar (fuel mass solved by
`je.maps.solve_targets`); 10 s per state at 51.2 kHz; a 60-2 wheel with pitch errors, edge jitter
and a 1 MHz timer; speed up-sampled to 51.2 kHz and down-sampled by 5. Train on s 1-6 (first 90 %
learning, last 10 % validation), test on s 6-10. Per state: the input conditioning (ours: the
cycle-synchronous average of the per-tooth speed, `es.cycle_average`, its weight alpha of the
newest cycle chosen on validation at K = 1000 among ALPHAS; alpha = 1 is the paper's raw
pipeline), then the delay grid (100..2000 step 100, 2500..5000 step 500) fitted by exact least
squares (deterministic, so one trial per delay: five trials would be five identical fits), best
on validation, then `fit.train` fine-tuning of that model; the paper's raw pipeline (alpha = 1)
at the same K beside. One all-states model beside. Writes
benchmarks/results/tdnn_protocol[_quick].json and the PNGs of the Table 5 / Fig. 6 / Fig. 10 /
Fig. 11 analogues.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import estimators as es
import fit
import jaxengine as je


HERE = os.path.dirname(os.path.abspath(__file__))
ACQ, DEC = 51200.0, 5
RATE = ACQ / DEC
SPEEDS = (1800.0, 2400.0, 3000.0)
BMEPS = (0.0, 0.45, 1.83, 3.22)
GRID = tuple(range(100, 2001, 100)) + tuple(range(2500, 5001, 500))
NOISE = {"timer_hz": 1e6, "jitter_s": 0.5e-6, "pitch_error_std_deg": 0.03}
ALPHAS = (1.0, 1.0 / 16, 1.0 / 64, 0.0)  # weight of the newest cycle in the speed average


def simulate_states(spec, speeds, bmeps, seconds, key):
    t0 = time.perf_counter()
    ops = je.OperatingPoint(speed_rpm=jnp.asarray(speeds))
    target = je.maps.solve_targets(
        spec,
        ops,
        quantity="bmep_bar",
        values=list(bmeps),
        vary="fuel_mass_mg",
        n_cycles=15,
        step_deg=0.5,
        output_step_deg=0.5,
    )
    t_target = time.perf_counter() - t0
    n_cycles = int(math.ceil(seconds * max(speeds) / 120.0)) + 2
    keys = jax.random.split(key, len(target.op.speed_rpm))
    run = jax.jit(
        jax.vmap(
            lambda o, k: je.simulate(
                spec, o, n_cycles=n_cycles, key=k, step_deg=0.5, output_step_deg=0.5
            )
        )
    )
    res = run(target.op, keys)
    jax.block_until_ready(res.pressure)
    return target, res, t_target, time.perf_counter() - t0 - t_target


def state_record(res_i, wheel, key, cycle_alpha=1.0):
    """(x, y, angle_deg, t0) of one state at the network rate; angle = crank angle per sample."""
    tt = je.sensors.toothed_wheel(
        res_i, wheel, timer_hz=NOISE["timer_hz"], jitter_s=NOISE["jitter_s"], key=key
    )
    x, y, t0 = es.records_from_result(
        res_i, tt.tooth_time, acquisition_rate_hz=ACQ, decimation=DEC, cycle_alpha=cycle_alpha
    )
    d = np.asarray(res_i.cycle_duration_s, np.float64)
    starts = np.concatenate([[0.0], np.cumsum(d)[:-1]])
    t_grid = (starts[:, None] + np.asarray(res_i.time, np.float64)).ravel()
    a_grid = (
        np.asarray(res_i.crank_angle_deg)[None, :] + 720.0 * np.arange(d.size)[:, None]
    ).ravel()
    angle = np.interp(t0 + np.arange(x.size) / RATE, t_grid, a_grid)
    return x, y, angle, t0


def split(x, y, angle, t0, train_s, test_s):
    def sl(a, b):
        return slice(max(0, int(round((a - t0) * RATE))), int(round((b - t0) * RATE)))

    tr, te = sl(*train_s), sl(*test_s)
    xl, yl = x[tr], y[tr]
    n_learn = int(0.9 * xl.size)
    return (
        [(xl[:n_learn], yl[:n_learn])],
        [(xl[n_learn:], yl[n_learn:])],
        (x[te], y[te], angle[te]),
    )


def scores(model, test, volume):
    x, y, angle = test
    p = np.asarray(model(jnp.asarray(x)))
    return prediction_scores(p, model.offset, test, volume)


def prediction_scores(p, o, test, volume):
    """Scores of a pressure prediction `p` of the test samples from sample `o` on."""
    _, y, angle = test
    yt, at = y[o : o + p.size], angle[o : o + p.size]
    idx, mask = es.cycle_windows(at)
    pe = es.peak_errors(yt, p, at, idx, mask)
    yc, grid = es.cycles_on_angle_grid(yt, at, 720)
    pc, _ = es.cycles_on_angle_grid(p, at, 720)
    m = np.asarray(es.msc(yc, pc))
    cum = np.asarray(es.cumulative_power(yc))
    h90 = es.harmonics_holding(yc, 0.9)
    dp = es.dpdt_near_peak(yt, p, at, idx, mask, rate_hz=RATE, window_s=0.03)
    mfb = es.mfb50_error(np.asarray(yc), np.asarray(pc), grid, volume)
    return {
        "r2": float(es.r2(jnp.asarray(yt), jnp.asarray(p))),
        "pmax_error_pct": 100 * pe["pmax_error"],
        "pmax_bias_pct": 100 * pe["pmax_bias"],
        "ploc_error_deg": pe["ploc_error_deg"],
        "ploc_bias_deg": pe["ploc_bias_deg"],
        "harmonics_90pct": h90,
        "msc_min_90pct": float(m[1 : h90 + 1].min()),
        "msc_mean_90pct": float(m[1 : h90 + 1].mean()),
        "msc_mean_first30": float(m[1:31].mean()),
        "msc": m[:61].tolist(),
        "cumulative_power": cum[:61].tolist(),
        "dpdt_mae_bar_per_ms": dp["dpdt_mae"] / 1e8,
        "dpdt_example": {
            "lag_ms": (1e3 * dp["lag_s"]).tolist(),
            "true_bar_per_ms": (dp["true"][0] / 1e8).tolist(),
            "pred_bar_per_ms": (dp["pred"][0] / 1e8).tolist(),
            "mae_per_lag_bar_per_ms": (dp["dpdt_mae_per_lag"] / 1e8).tolist(),
        },
        "mfb50_error_deg": mfb["mfb50_error_deg"],
        "skill_pmax": es.cycle_skill(np.max(yc, axis=1), np.max(pc, axis=1)),
        "skill_imep": es.cycle_skill(
            np.asarray(je.analysis.imep(yc, volume)), np.asarray(je.analysis.imep(pc, volume))
        ),
        "n_test_cycles": int(idx.shape[0]),
    }


def mean_cycle_prediction(learn_records, test):
    """The mean cycle of the training records, read at each test sample's crank angle: the
    prediction of a map that knows only the state (B1, one state's records) or the engine (B0,
    all states' records)."""
    cycles = []
    for x, y, angle in learn_records:
        c, grid = es.cycles_on_angle_grid(y, angle, 720)
        cycles.append(np.asarray(c))
    mean = np.concatenate(cycles).mean(axis=0)
    phase = (np.asarray(test[2]) + 360.0) % 720.0 - 360.0
    return np.interp(phase, grid, mean, period=720.0)


def baselines(records, train_s, test_s, volume):
    """B0 and B1 scored on each state's test samples with the same scores as the models.
    `records`: (x, y, angle, t0) of each state (`state_record`); the training span (learning
    and validation) makes the mean cycles."""
    learn, tests = [], []
    for x, y, angle, t0 in records:
        tr, te = (
            slice(max(0, int(round((a - t0) * RATE))), int(round((b - t0) * RATE)))
            for a, b in (train_s, test_s)
        )
        learn.append((x[tr], y[tr], angle[tr]))
        tests.append((x[te], y[te], angle[te]))
    out = []
    for i, test in enumerate(tests):
        b1 = mean_cycle_prediction([learn[i]], test)
        b0 = mean_cycle_prediction(learn, test)
        out.append(
            {
                "B1_state_mean_cycle": prediction_scores(b1, 0, test, volume),
                "B0_all_states_mean_cycle": prediction_scores(b0, 0, test, volume),
            }
        )
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--budget-min", type=float, default=40.0)
    ap.add_argument("--steps", type=int, default=200, help="fine-tuning steps of the best model")
    ap.add_argument(
        "--peak-weight",
        type=float,
        default=0.0,
        help="rerun only the final models with fit.peak_weighted_loss at the K of the saved "
        "results (writes tdnn_protocol_peak.json)",
    )
    ap.add_argument(
        "--baselines",
        action="store_true",
        help="score only B0 and B1 (mean cycles of the training span) on the same test samples "
        "and the cycle-to-cycle variation of each state (writes tdnn_protocol_baselines.json)",
    )
    args = ap.parse_args()
    start = time.perf_counter()
    budget_s = 60.0 * args.budget_min
    if args.quick:
        speeds, bmeps, seconds = (1800.0, 3000.0), (1.83,), 3.0
        train_s, test_s, grid, steps = (0.5, 2.0), (2.0, 3.0), (200, 500, 1000), 40
        alphas, k_alpha = (1.0, 0.0), 500
    else:
        speeds, bmeps, seconds = SPEEDS, BMEPS, 10.0
        train_s, test_s, grid, steps = (1.0, 6.0), (6.0, 10.0), GRID, args.steps
        alphas, k_alpha = ALPHAS, 1000
    spec = je.presets.get("changfa-186f")
    g = spec.geometry
    rng = np.random.default_rng(7)
    wheel = je.sensors.ToothedWheel(
        "60-2",
        offset_deg=-84.0,
        pitch_error_deg=NOISE["pitch_error_std_deg"] * rng.standard_normal(58),
    )
    target, res, t_target, t_sim = simulate_states(
        spec, speeds, bmeps, seconds + 0.2, jax.random.key(2021)
    )
    print(f"targeting {t_target:.1f} s, simulation {t_sim:.1f} s")
    grid_deg = -360.0 + np.arange(720.0)
    volume = np.asarray(
        je.kinematics.volume(
            grid_deg,
            bore=g.bore,
            stroke=g.stroke,
            conrod=g.conrod,
            compression_ratio=g.compression_ratio,
            pin_offset=g.pin_offset,
        )
    )
    n_states = len(target.op.speed_rpm)
    if args.baselines:
        return baseline_run(args, res, target, wheel, volume, bmeps, speeds, train_s, test_s)
    states, data, by_alpha = [], [], []
    for i in range(n_states):
        res_i = jax.tree.map(lambda a: a[i], res)
        # One noise draw per state; each alpha conditions the same tooth times.
        recs = {
            a: split(*state_record(res_i, wheel, jax.random.key(100 + i), a), train_s, test_s)
            for a in alphas
        }
        by_alpha.append(recs)
        choice = {}
        for a, (learn, val, _) in recs.items():
            _, info = fit.fit_tdnn(learn, k_alpha, val_records=val, steps=0, rate_hz=RATE)
            choice[a] = info.val_r2
        a_best = max(choice, key=choice.get)
        data.append(recs[a_best])
        states.append(
            {
                "speed_rpm": float(target.op.speed_rpm[i]),
                "bmep_target_bar": float(np.tile(bmeps, len(speeds))[i]),
                "bmep_bar": float(np.mean(res_i.bmep_pa) / 1e5),
                "fuel_mass_mg": float(target.op.fuel_mass_mg[i]),
                "pmax_bar": float(np.mean(res_i.pmax_pa) / 1e5),
                "cycle_alpha": a_best,
                "alpha_val_r2": {str(a): v for a, v in choice.items()},
            }
        )
        print(f"state {i}: alpha {a_best} (val R2 at K={k_alpha}: {choice})")
    if args.peak_weight > 0:
        return peak_rerun(args, data, states, volume, start)
    skipped = []
    per_state_s = (budget_s - (time.perf_counter() - start)) / (n_states + 1)
    for i, (learn, val, test) in enumerate(data):
        st = states[i]
        st["grid"] = []
        best = None
        deadline = time.perf_counter() + 0.8 * per_state_s
        for k in grid:
            if time.perf_counter() > deadline and k > 1000:
                skipped.append({"state": i, "n_delays": k})
                continue
            t = time.perf_counter()
            # One ridge value above K = 2000 (each is a K^3 Cholesky); three below.
            ridge = (1e-5,) if k > 2000 else (1e-7, 1e-5, 1e-3)
            model, info = fit.fit_tdnn(
                learn, k, val_records=val, steps=0, rate_hz=RATE, ridge=ridge
            )
            r2_test = fit.tdnn.least_squares.evaluate_r2(model, [test[:2]])
            st["grid"].append(
                {
                    "n_delays": k,
                    "val_r2": info.val_r2,
                    "test_r2": r2_test,
                    "ridge": info.ridge,
                    "fit_s": time.perf_counter() - t,
                }
            )
            if best is None or info.val_r2 > best[1]:
                best = (k, info.val_r2)
        k_best = best[0]
        t = time.perf_counter()
        model, info = fit.fit_tdnn(learn, k_best, val_records=val, steps=steps, rate_hz=RATE)
        st["best"] = {
            "n_delays": k_best,
            "fit_s": time.perf_counter() - t,
            "kept": info.kept,
            "val_r2_least_squares": info.val_r2_least_squares,
            "val_r2": info.val_r2,
            **scores(model, test, volume),
        }
        # The paper's raw pipeline (no cycle averaging) at the same K.
        l1, v1, t1 = by_alpha[i][1.0]
        raw_model, _ = fit.fit_tdnn(l1, k_best, val_records=v1, steps=0, rate_hz=RATE)
        st["paper_pipeline"] = {
            "n_delays": k_best,
            "cycle_alpha": 1.0,
            **scores(raw_model, t1, volume),
        }
        for key in ("msc", "cumulative_power", "dpdt_example"):
            st["paper_pipeline"].pop(key)
        b = st["best"]
        print(
            f"state {i}: {st['speed_rpm']:.0f} rpm {st['bmep_bar']:.2f} bar  K={k_best} "
            f"R2 {b['r2']:.4f}  Pmax {b['pmax_error_pct']:.2f} %  "
            f"Ploc {b['ploc_error_deg']:.2f} deg"
            f"  MSC>= {b['msc_min_90pct']:.3f} ({b['harmonics_90pct']} harmonics)  "
            f"alpha {st['cycle_alpha']}  raw-pipeline R2 {st['paper_pipeline']['r2']:.4f}  "
            f"[{time.perf_counter() - start:.0f} s]"
        )
    # One model for all states.
    # One model for all states: one conditioning for all, alpha chosen on validation at k_alpha.
    k_all = 2000 if not args.quick else 500
    t = time.perf_counter()
    choice_all = {}
    for a in alphas:
        _, info = fit.fit_tdnn(
            [r for d in by_alpha for r in d[a][0]],
            k_alpha,
            val_records=[r for d in by_alpha for r in d[a][1]],
            steps=0,
            rate_hz=RATE,
        )
        choice_all[a] = info.val_r2
    a_all = max(choice_all, key=choice_all.get)
    data_all = [d[a_all] for d in by_alpha]
    learn_all = [r for d in data_all for r in d[0]]
    val_all = [r for d in data_all for r in d[1]]
    model_all, info_all = fit.fit_tdnn(learn_all, k_all, val_records=val_all, steps=steps)
    all_states = {
        "n_delays": k_all,
        "cycle_alpha": a_all,
        "alpha_val_r2": {str(a): v for a, v in choice_all.items()},
        "fit_s": time.perf_counter() - t,
        "kept": info_all.kept,
        "per_state": [scores(model_all, d[2], volume) for d in data_all],
    }
    for s in all_states["per_state"]:
        for key in ("msc", "cumulative_power", "dpdt_example"):
            s.pop(key)
    out = {
        "benchmark": "tdnn_protocol",
        "quick": args.quick,
        "engine": "changfa-186f",
        "noise": NOISE,
        "acquisition_rate_hz": ACQ,
        "network_rate_hz": RATE,
        "train_s": train_s,
        "test_s": test_s,
        "delay_grid": list(grid),
        "trials_per_delay": 1,
        "cycle_alphas": list(alphas),
        "alpha_chosen_at_n_delays": k_alpha,
        "linear_range": "tanh pre-activation std 0.01 (fit.least_squares_tdnn linear_range)",
        "trials_note": "exact least squares is deterministic: 5 trials would give 5 identical fits",
        "budget_min": args.budget_min,
        "skipped_for_budget": skipped,
        "fine_tuning_steps": steps,
        "states": states,
        "all_states_model": all_states,
        "wall_s": time.perf_counter() - start,
        "targeting_s": t_target,
        "simulation_s": t_sim,
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "machine": platform.machine(),
    }
    name = "tdnn_protocol_quick" if args.quick else "tdnn_protocol"
    path = os.path.join(HERE, "results", f"{name}.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    plots(out, os.path.join(HERE, "results", name))
    print(f"wrote {path} ({out['wall_s']:.0f} s)")


def baseline_run(args, res, target, wheel, volume, bmeps, speeds, train_s, test_s):
    """B0/B1 and the cycle-to-cycle variation per state, written beside the protocol's JSON."""
    records, ccv = [], []
    for i in range(len(target.op.speed_rpm)):
        res_i = jax.tree.map(lambda a: a[i], res)
        records.append(state_record(res_i, wheel, jax.random.key(100 + i), 1.0))
        imep = np.asarray(res_i.imep_pa)[:, 0]
        pmax = np.asarray(res_i.pmax_pa)[:, 0]
        ccv.append(
            {
                "speed_rpm": float(target.op.speed_rpm[i]),
                "bmep_target_bar": float(np.tile(bmeps, len(speeds))[i]),
                "imep_cov_pct": float(100 * np.std(imep) / abs(np.mean(imep))),
                "pmax_cov_pct": float(100 * np.std(pmax) / np.mean(pmax)),
            }
        )
    scored = baselines(records, train_s, test_s, volume)
    out = {
        "benchmark": "tdnn_protocol baselines",
        "quick": args.quick,
        "engine": "changfa-186f (preset cycle-to-cycle variation)",
        "train_s": list(train_s),
        "test_s": list(test_s),
        "baselines": "B1: the mean cycle of the state's training span (learning + validation), "
        "B0: the mean of all states' training spans; read at each test sample's crank angle",
        "states": [c | b for c, b in zip(ccv, scored)],
    }
    name = "tdnn_protocol_baselines_quick" if args.quick else "tdnn_protocol_baselines"
    path = os.path.join(HERE, "results", name + ".json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    for st in out["states"]:
        b1 = st["B1_state_mean_cycle"]
        print(
            f"{st['speed_rpm']:.0f} rpm {st['bmep_target_bar']} bar: IMEP COV "
            f"{st['imep_cov_pct']:.2f} %, B1 R2 {b1['r2']:.5f}, "
            f"Pmax err {b1['pmax_error_pct']:.2f} %"
        )
    print("->", path)


def peak_rerun(args, data, states, volume, start):
    """Per-state models at the saved best K, fine-tuned on the peak-weighted loss."""
    name = "tdnn_protocol_quick" if args.quick else "tdnn_protocol"
    with open(os.path.join(HERE, "results", f"{name}.json")) as f:
        saved = json.load(f)["states"]
    for st, old, (learn, val, test) in zip(states, saved, data):
        k = old["best"]["n_delays"]
        t = time.perf_counter()
        model, info = fit.fit_tdnn(
            learn,
            k,
            val_records=val,
            steps=300,
            batch_size=8,
            learning_rate=1e-4,
            peak_weight=args.peak_weight,
            rate_hz=RATE,
        )
        st["best"] = {
            "n_delays": k,
            "fit_s": time.perf_counter() - t,
            **scores(model, test, volume),
        }
        st["least_squares_r2"] = old["best"]["r2"]
        b = st["best"]
        print(
            f"{st['speed_rpm']:.0f} rpm {st['bmep_bar']:.2f} bar K={k} R2 {b['r2']:.4f} "
            f"Pmax {b['pmax_error_pct']:.2f} % Ploc {b['ploc_error_deg']:.2f} deg "
            f"MSC>= {b['msc_min_90pct']:.3f} [{time.perf_counter() - start:.0f} s]"
        )
    out = {
        "benchmark": "tdnn_protocol_peak",
        "peak_weight": args.peak_weight,
        "steps": 300,
        "noise": NOISE,
        "states": states,
        "wall_s": time.perf_counter() - start,
    }
    path = os.path.join(HERE, "results", f"{name}_peak.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    print(f"wrote {path}")


def plots(out, prefix):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    states = out["states"]
    label = [f"{s['speed_rpm']:.0f} rpm / {s['bmep_target_bar']:.2f} bar" for s in states]
    # Table 5 analogue.
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(states) + 1))
    ax.axis("off")
    rows = [
        [
            lb,
            f"{s['best']['pmax_bias_pct']:+.2f} ({s['best']['pmax_error_pct']:.2f})",
            f"{s['best']['ploc_bias_deg']:+.2f} ({s['best']['ploc_error_deg']:.2f})",
            f"{s['best']['r2']:.4f}",
            str(s["best"]["n_delays"]),
        ]
        for lb, s in zip(label, states)
    ]
    ax.table(
        cellText=rows,
        colLabels=["state", "Pmax err % (mean |.|)", "Ploc err deg (mean |.|)", "R2", "K"],
        loc="center",
    )
    ax.set_title("Table 5 analogue: peak errors on the test split")
    fig.savefig(prefix + "_table5.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    # Fig. 6 analogue.
    fig, ax = plt.subplots(figsize=(7, 4.5))
    speeds = sorted({s["speed_rpm"] for s in states})
    loads = sorted({s["bmep_target_bar"] for s in states})
    for lb, s in zip(label, states):
        k = [g["n_delays"] for g in s["grid"]]
        ax.plot(
            k,
            [g["test_r2"] for g in s["grid"]],
            marker=".",
            label=lb,
            color=f"C{loads.index(s['bmep_target_bar'])}",
            linestyle=("-", "--", ":")[speeds.index(s["speed_rpm"]) % 3],
        )
    ax.set_xscale("log")
    ax.set_xlabel("delays K (samples at 10.24 kHz)")
    ax.set_ylabel("test R2")
    ax.set_ylim(max(0.5, ax.get_ylim()[0]), 1.0)
    ax.legend(fontsize=6)
    ax.set_title("Fig. 6 analogue: R2 vs delay")
    fig.savefig(prefix + "_fig6.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    # Fig. 10 analogue.
    msc = np.array([s["best"]["msc"] for s in states])
    cum = np.array([s["best"]["cumulative_power"] for s in states])
    r = np.arange(msc.shape[1])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(r[1:], msc.mean(0)[1:], label="MSC (mean over states)")
    ax.fill_between(r[1:], msc.min(0)[1:], msc.max(0)[1:], alpha=0.3)
    ax.plot(r[1:], cum.mean(0)[1:], label="cumulative power")
    ax.set_xscale("log")
    ax.set_xlabel("harmonic of the 720 deg cycle")
    ax.legend()
    ax.set_title("Fig. 10 analogue: MSC and cumulative power (test)")
    fig.savefig(prefix + "_fig10.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    # Fig. 11 analogue: the first state's dp/dt around one peak.
    ex = states[0]["best"]["dpdt_example"]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(ex["lag_ms"], ex["true_bar_per_ms"], label="target")
    ax.plot(ex["lag_ms"], ex["pred_bar_per_ms"], label="TDNN")
    ax.set_xlabel("time from peak (ms)")
    ax.set_ylabel("dp/dt (bar/ms)")
    ax.legend()
    ax.set_title(f"Fig. 11 analogue: {label[0]}")
    fig.savefig(prefix + "_fig11.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    import sys

    if len(sys.argv) == 3 and sys.argv[1] == "--replot":  # redraw the PNGs from a results JSON
        with open(sys.argv[2]) as f:
            plots(json.load(f), sys.argv[2][: -len(".json")])
    else:
        main()
