"""TDNN variants beside paper 001's: crank-angle domain, wider network, training through the
simulator (fresh batches, self-supervised), and a multi-cylinder dmb-i4 model.

    python benchmarks/tdnn_variants.py [--quick]

changfa-186f at 1800 / 2400 / 3000 rpm (fuel mass of the protocol's 1.83 bar BMEP states when
benchmarks/results/tdnn_protocol.json exists, else 12 mg), 6 s records, same wheel noise as the
protocol (pitch errors 0.03 deg rms, 0.5 us jitter, 1 MHz timer). Train s 1-4 (90/10), test
s 4-6. Writes benchmarks/results/tdnn_variants[_quick].json.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

import estimators as es
import fit
import jaxengine as je
from estimators.tdnn.crank_input import crank_record
from fit.tdnn.simulated import batch_records, self_supervised_loss, simulated_batches


HERE = os.path.dirname(os.path.abspath(__file__))
NOISE = {"timer_hz": 1e6, "jitter_s": 0.5e-6, "pitch_error_std_deg": 0.03}


def wheel_with_errors():
    rng = np.random.default_rng(7)
    return je.sensors.ToothedWheel(
        "60-2",
        offset_deg=-84.0,
        pitch_error_deg=NOISE["pitch_error_std_deg"] * rng.standard_normal(58),
    )


def crank_scores(model, x, y, a0):
    p = np.asarray(model(jnp.asarray(x)))
    o = model.offset
    yt = np.asarray(y)[o : o + p.size]
    ang = a0 + o + np.arange(p.size)
    idx, mask = es.cycle_windows(ang)
    pe = es.peak_errors(yt, p, ang, idx, mask)
    yc, _ = es.cycles_on_angle_grid(yt, ang, 720)
    pc, _ = es.cycles_on_angle_grid(p, ang, 720)
    m = np.asarray(es.msc(yc, pc))
    h90 = es.harmonics_holding(yc, 0.9)
    return {
        "r2": float(es.r2(jnp.asarray(yt), jnp.asarray(p))),
        "pmax_error_pct": 100 * pe["pmax_error"],
        "ploc_error_deg": pe["ploc_error_deg"],
        "msc_min_90pct": float(m[1 : h90 + 1].min()),
        "harmonics_90pct": h90,
    }


def split_deg(x, y, a0, train_deg, test_deg):
    i = lambda a: int(round(a - a0))
    xl, yl = x[i(train_deg[0]) : i(train_deg[1])], y[i(train_deg[0]) : i(train_deg[1])]
    n = int(0.9 * xl.shape[0])
    te = slice(i(test_deg[0]), i(test_deg[1]))
    a_learn = a0 + i(train_deg[0])
    return [(xl[:n], yl[:n])], [(xl[n:], yl[n:])], (x[te], y[te], a0 + i(test_deg[0])), a_learn


def simulate(spec, ops, n_cycles, key):
    run = jax.jit(
        jax.vmap(
            lambda o, k: je.simulate(
                spec, o, n_cycles=n_cycles, key=k, step_deg=0.5, output_step_deg=0.5
            )
        )
    )
    res = run(ops, jax.random.split(key, ops.speed_rpm.shape[0]))
    jax.block_until_ready(res.pressure)
    return res


def save(out, args, start):
    out["wall_s"] = time.perf_counter() - start
    name = "tdnn_variants_quick" if args.quick else "tdnn_variants"
    with open(os.path.join(HERE, "results", f"{name}.json"), "w") as f:
        json.dump(out, f, indent=1)
    print("wrote", name, f"{out['wall_s']:.0f} s")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=["simulated"], help="rerun one section into the JSON")
    args = ap.parse_args()
    start = time.perf_counter()
    out = {"benchmark": "tdnn_variants", "quick": args.quick, "noise": NOISE}
    name = "tdnn_variants_quick" if args.quick else "tdnn_variants"
    if args.only:
        out = json.load(open(os.path.join(HERE, "results", f"{name}.json")))
    spec = je.presets.get("changfa-186f")
    speeds = np.array([1800.0, 2400.0, 3000.0])
    fuel = np.full(3, 12.0)
    proto = os.path.join(HERE, "results", "tdnn_protocol.json")
    if os.path.exists(proto):
        st = json.load(open(proto))["states"]
        fuel = np.array(
            [
                [
                    s["fuel_mass_mg"]
                    for s in st
                    if s["speed_rpm"] == v and s["bmep_target_bar"] == 1.83
                ][0]
                for v in speeds
            ]
        )
    seconds = 3.0 if args.quick else 6.0
    n_cycles = int(np.ceil(seconds * 3000 / 120)) + 2
    res = simulate(
        spec,
        je.OperatingPoint(speed_rpm=jnp.asarray(speeds), fuel_mass_mg=jnp.asarray(fuel)),
        n_cycles,
        jax.random.key(5),
    )
    wheel = wheel_with_errors()
    k_crank, steps = (720, 30) if args.quick else (1440, 150)
    # Per-state crank-angle records: train on the first 2/3 of the record, test on the rest.
    recs = []
    for i, v in enumerate(speeds):
        r = jax.tree.map(lambda a: a[i], res)
        tt = je.sensors.toothed_wheel(
            r,
            wheel,
            timer_hz=NOISE["timer_hz"],
            jitter_s=NOISE["jitter_s"],
            key=jax.random.key(10 + i),
        )
        x, y, a0 = crank_record(r, tt.tooth_time, tt.tooth_angle_deg, tt.tooth_cycle)
        deg = v * 6.0  # deg per second
        recs.append(
            split_deg(
                np.asarray(x),
                np.asarray(y),
                a0,
                (1.0 * deg, 4.0 * deg * seconds / 6),
                (4.0 * deg * seconds / 6, seconds * deg - 30),
            )
        )
    if not args.only:
        out["states"] = [
            {"speed_rpm": float(v), "fuel_mass_mg": float(f)} for v, f in zip(speeds, fuel)
        ]
    # 1. Crank-angle TDNN, one model per state and one for all states.
    run = lambda section: not args.only or args.only == section
    if run("crank"):
        for i, (learn, val, test, _) in enumerate(recs):
            m, info = fit.fit_tdnn(
                learn, k_crank, val_records=val, steps=0, rate_hz=1.0, decimation=1, domain="crank"
            )
            out["states"][i]["crank_per_state"] = crank_scores(m, *test)
            ml, _ = fit.fit_tdnn(
                learn,
                k_crank,
                val_records=val,
                steps=0,
                rate_hz=1.0,
                decimation=1,
                domain="crank",
                lead=k_crank // 2,
            )
            out["states"][i]["crank_per_state_lead"] = crank_scores(ml, *test)
        learn_all = [r for d in recs for r in d[0]]
        val_all = [r for d in recs for r in d[1]]
        for feat in ("speed", "energy"):
            m_all, _ = fit.fit_tdnn(
                learn_all,
                k_crank,
                val_records=val_all,
                steps=0,
                rate_hz=1.0,
                decimation=1,
                domain="crank",
                feature=feat,
            )
            for i, d in enumerate(recs):
                out["states"][i][f"crank_all_states_{feat}"] = crank_scores(m_all, *d[2])
        print(
            "crank-angle models",
            json.dumps(out["states"], indent=0)[:2000],
            f"[{time.perf_counter() - start:.0f} s]",
        )
        save(out, args, start)
        # 2. Wider crank network (4 units), fine-tuned from least squares with fit.train.
        t = time.perf_counter()
        m_w, info_w = fit.fit_tdnn(
            learn_all,
            k_crank,
            val_records=val_all,
            steps=steps,
            hidden=4,
            rate_hz=1.0,
            decimation=1,
            domain="crank",
            learning_rate=1e-4,
            feature="energy",
        )
        out["wider_all_states"] = {
            "hidden": 4,
            "feature": "energy",
            "kept": info_w.kept,
            "val_r2_least_squares": info_w.val_r2_least_squares,
            "val_r2": info_w.val_r2,
            "fit_s": time.perf_counter() - t,
            "per_state": [crank_scores(m_w, *d[2]) for d in recs],
        }
        print("wider", out["wider_all_states"], f"[{time.perf_counter() - start:.0f} s]")
        save(out, args, start)
    # 3a. Training on freshly simulated batches (no files): least squares on one simulated draw,
    # then fit.train with a new random batch (operating point + CCV + wheel noise) every step.
    tmpl = es.TDNN(
        k_crank, rate_hz=1.0, decimation=1, domain="crank", feature="energy", key=jax.random.key(0)
    )
    n_cyc_sim = int(np.ceil((k_crank - 1 + 720 + 60) / 720))
    sample = simulated_batches(
        spec,
        tmpl,
        batch=4,
        n_cycles=n_cyc_sim,
        out_len=720,
        speed_rpm=(1800.0, 3000.0),
        fuel_mass_mg=(float(fuel.min()) * 0.5, float(fuel.max()) * 1.5),
        wheel=wheel,
        jitter_s=NOISE["jitter_s"],
        timer_hz=NOISE["timer_hz"],
    )
    t = time.perf_counter()
    draws = jax.jit(jax.vmap(sample))
    flat = lambda d: jax.tree.map(lambda a: a.reshape((-1,) + a.shape[2:]), d)
    draw = flat(draws(jax.random.split(jax.random.key(99), 4 if args.quick else 16)))
    val_draw = flat(draws(jax.random.split(jax.random.key(98), 2 if args.quick else 4)))
    init_recs = batch_records(draw, k_crank)
    m_sim, _, _ = fit.least_squares_tdnn(
        init_recs,
        k_crank,
        val_records=batch_records(val_draw, k_crank),
        rate_hz=1.0,
        decimation=1,
        domain="crank",
        feature="energy",
    )
    t_init = time.perf_counter() - t
    scores_init = [crank_scores(m_sim, *d[2]) for d in recs]
    sim_loss = lambda m, b: fit.tdnn_loss(m, b)
    t = time.perf_counter()
    m_sim2, rep = fit.train(
        m_sim,
        sim_loss,
        sample=sample,
        optimizer=optax.adam(1e-4),
        steps=steps,
        progress=False,
        key=jax.random.key(3),
        description="TDNN sim",
    )
    out["simulated_batches"] = {
        "n_delays": k_crank,
        "init_draw_windows": int(draw["x"].shape[0]),
        "init_s": t_init,
        "per_state_after_least_squares_on_one_draw": scores_init,
        "train_steps": rep.steps,
        "train_s": time.perf_counter() - t,
        "compile_s": rep.compile_s,
        "train_loss_first_last": [float(rep.train_loss[0]), float(rep.train_loss[-1])],
        "per_state_after_training": [crank_scores(m_sim2, *d[2]) for d in recs],
    }
    print("simulated", out["simulated_batches"], f"[{time.perf_counter() - start:.0f} s]")
    save(out, args, start)
    if args.only:
        save(out, args, start)
        return
    # 3b. Self-supervised: measured speed only; the loss is the rigid-crank energy mismatch.
    k_ss = 720
    ss_loss = self_supervised_loss(spec)
    x_all = np.concatenate([np.asarray(r[0]) for r in learn_all])
    model_ss = es.TDNN(
        k_ss,
        lead=k_ss // 2,
        activation="identity",
        rate_hz=1.0,
        decimation=1,
        domain="crank",
        key=jax.random.key(1),
        x_norm=es.Normaliser(float(x_all.mean()), float(x_all.std())),
        y_norm=es.Normaliser(20e5, 20e5),
    )
    model_ss = eqx.tree_at(lambda m: m.weight, model_ss, 0.01 * model_ss.weight)
    xs, angs = [], []
    s_len, off = 360, model_ss.offset
    for d in recs:
        xl = np.asarray(d[0][0][0])
        for st in range(0, xl.shape[0] - (k_ss - 1 + s_len) + 1, s_len):
            xs.append(xl[st : st + k_ss - 1 + s_len])
            angs.append(d[3] + st + off + np.arange(s_len))
    ss_data = {"x": jnp.asarray(np.stack(xs)), "angle_deg": jnp.asarray(np.stack(angs))}
    t = time.perf_counter()
    m_ss, rep_ss = fit.train(
        model_ss,
        ss_loss,
        ss_data,
        optimizer=optax.adam(3e-3),
        steps=steps * 2,
        batch_size=16,
        progress=False,
        key=jax.random.key(4),
    )
    ss = {
        "n_delays": k_ss,
        "lead": k_ss // 2,
        "activation": "identity",
        "windows": len(xs),
        "crank_parameters": "spec nominal (no crank identification)",
        "train_s": time.perf_counter() - t,
        "steps": rep_ss.steps,
        "loss_first_last": [float(rep_ss.train_loss[0]), float(rep_ss.train_loss[-1])],
        "per_state": [crank_scores(m_ss, *d[2]) for d in recs],
    }
    print("self-supervised", ss, f"[{time.perf_counter() - start:.0f} s]")
    out["self_supervised"] = ss
    save(out, args, start)
    # 4. Multi-cylinder: dmb-i4, one crank-angle TDNN per cylinder from the one wheel.
    spec4 = je.presets.get("dmb-i4")
    ops4 = je.OperatingPoint(
        speed_rpm=jnp.asarray([2000.0, 3000.0]),
        intake_pressure_bar=jnp.asarray([0.6, 0.8]),
        spark_advance_deg=jnp.asarray([25.0, 30.0]),
    )
    sec4 = 2.0 if args.quick else 4.0
    res4 = simulate(spec4, ops4, int(np.ceil(sec4 * 3000 / 120)) + 2, jax.random.key(8))
    k4 = 720 if args.quick else 1440
    multi = []
    for i, v in enumerate([2000.0, 3000.0]):
        r = jax.tree.map(lambda a: a[i], res4)
        tt = je.sensors.toothed_wheel(
            r,
            wheel,
            timer_hz=NOISE["timer_hz"],
            jitter_s=NOISE["jitter_s"],
            key=jax.random.key(20 + i),
        )
        phases = np.asarray(r.cylinder_phase_deg)
        per_cyl = [
            crank_record(r, tt.tooth_time, tt.tooth_angle_deg, tt.tooth_cycle, cylinder=c)
            for c in range(4)
        ]
        # Interleaved target on cylinder 1's axis: at each angle the pressure of the cylinder
        # within +-90 deg of its own firing TDC (the firing order as the cam sensor gives it).
        lo = max(int(round(p_[2])) for p_ in per_cyl)
        hi = min(int(round(p_[2])) + p_[0].shape[0] for p_ in per_cyl)
        ang = np.arange(lo, hi, dtype=np.float64)
        x = np.asarray(per_cyl[0][0])[
            lo - int(round(per_cyl[0][2])) : hi - int(round(per_cyl[0][2]))
        ]
        ys = np.stack(
            [np.asarray(p_[1])[lo - int(round(p_[2])) : hi - int(round(p_[2]))] for p_ in per_cyl]
        )
        own = (ang[None, :] - phases[:, None] + 360.0) % 720.0 - 360.0
        owner = np.argmin(np.abs(own), axis=0)
        y = ys[owner, np.arange(ang.size)]
        deg = v * 6.0
        n = ang.size
        cut = int(0.65 * n)
        n_l = int(0.9 * cut)
        m4, _ = fit.fit_tdnn(
            [(x[:n_l], y[:n_l])],
            k4,
            val_records=[(x[n_l:cut], y[n_l:cut])],
            steps=0,
            rate_hz=1.0,
            decimation=1,
            domain="crank",
            feature="energy",
        )
        p = np.asarray(m4(jnp.asarray(x[cut:])))
        o = m4.offset
        a_t = ang[cut + o : cut + o + p.size]
        row = {"speed_rpm": v, "cylinders": []}
        for c in range(4):
            yt = ys[c, cut + o : cut + o + p.size]
            own_c = a_t - phases[c]
            win = np.abs((own_c + 360.0) % 720.0 - 360.0) < 90.0
            idx, mask = es.cycle_windows(own_c)
            mask = mask & win[idx]
            pe = es.peak_errors(yt, p, own_c, idx, mask)
            row["cylinders"].append(
                {
                    "cylinder": c + 1,
                    "r2_within_90deg_of_tdc": float(
                        es.r2(jnp.asarray(yt[win]), jnp.asarray(p[win]))
                    ),
                    "pmax_error_pct": 100 * pe["pmax_error"],
                    "ploc_error_deg": pe["ploc_error_deg"],
                }
            )
        multi.append(row)
    out["dmb_i4"] = {
        "n_delays": k4,
        "feature": "energy",
        "target": "interleaved: at each angle the cylinder within 90 deg of its TDC",
        "states": multi,
    }
    print("dmb-i4", multi, f"[{time.perf_counter() - start:.0f} s]")
    save(out, args, start)
    # 5. Tooth-timing noise: paper's time-domain TDNN, 2400 rpm, K = 2000, pitch errors kept.
    levels = {
        "exact_timing": (None, 0.0),
        "bench_80MHz_0.1us": (80e6, 0.1e-6),
        "ecu_1MHz_0.5us": (1e6, 0.5e-6),
    }
    r = jax.tree.map(lambda a: a[1], res)
    sens = {}
    for name, (timer, jit) in levels.items():
        tt = je.sensors.toothed_wheel(
            r, wheel, timer_hz=timer, jitter_s=jit, key=jax.random.key(30)
        )
        x, y, t0 = es.records_from_result(r, tt.tooth_time)
        i0 = lambda t: int(round((t - t0) * 10240.0))
        a, b, c_ = i0(1.0), i0(0.9 * (4.0 * seconds / 6 - 1.0) + 1.0), i0(4.0 * seconds / 6)
        k_t = 1000 if args.quick else 2000
        m_t, info_t = fit.fit_tdnn(
            [(x[a:b], y[a:b])], k_t, val_records=[(x[b:c_], y[b:c_])], steps=0
        )
        xt, yt = x[c_:], y[c_:]
        pt = np.asarray(m_t(jnp.asarray(xt)))
        yt = yt[m_t.offset : m_t.offset + pt.size]
        sens[name] = {
            "r2": float(es.r2(jnp.asarray(yt), jnp.asarray(pt))),
            "record_max_bias_pct": float(100 * (pt.max() - yt.max()) / yt.max()),
        }
    out["timing_noise_2400rpm"] = {"n_delays": 1000 if args.quick else 2000, "levels": sens}
    print("noise", sens)
    save(out, args, start)


if __name__ == "__main__":
    main()
