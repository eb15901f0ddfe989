"""Self-supervised TDNN (no pressure) on simulated changfa-186f, with an identified crank.

    python benchmarks/tdnn_self_supervised.py [--quick]

1. Crank: `fit.identify_crank` from a perturbed start (inertias x1.25, stiffness x0.8, damping
   x1.5) on a 2-cycle calibration record with pressure at 1800 rpm (a bench, once); the fitted
   spec is what the self-supervised fit uses.
2. States 1800 / 2400 / 3000 rpm at BMEP 1.83 bar (fuel mass from the protocol's targeting,
   benchmarks/results/tdnn_protocol.json), 10 s each, the protocol's wheel (0.03 deg rms pitch
   errors, 0.5 us jitter, 1 MHz timer) and split (learn s 1-5.5, validate 5.5-6, test 6-10).
3. Speed: pitch errors removed (three cases: the wheel's true errors as a bench would measure
   them; `je.sensors.learn_pitch_errors` on the learning edges; none), cycle-averaged
   (`cycle_alpha=0`). `fit.self_supervised_tdnn` (exact least squares of the rigid-crank energy
   balance) at K = 720; the pressure is used only to score the test split.
Writes benchmarks/results/tdnn_self_supervised[_quick].json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from tdnn_protocol import ACQ, DEC, NOISE, RATE, scores

import estimators as es
import fit
import jaxengine as je


HERE = os.path.dirname(os.path.abspath(__file__))


def identified_spec(spec, fuel_mg):
    c = spec.crank
    start = eqx.tree_at(
        lambda s: (s.crank.inertia, s.crank.stiffness, s.crank.damping),
        spec,
        (c.inertia * 1.25, c.stiffness * 0.8, c.damping * 1.5),
    )
    op = je.OperatingPoint(speed_rpm=1800.0, fuel_mass_mg=fuel_mg)
    res = je.simulate(spec, op, n_cycles=2, key=jax.random.key(5), output_step_deg=0.5)
    t = time.perf_counter()
    fitted, report = fit.identify_crank(start, res, substeps=1)
    rel = lambda a, b: (np.asarray(a) / np.asarray(b) - 1.0).round(4).tolist()
    total = lambda s: float(np.sum(s.crank.inertia))
    return fitted, {
        "source": "fit.identify_crank, 1800 rpm calibration record (2 cycles, with pressure), "
        "start: inertias x1.25, stiffness x0.8, damping x1.5",
        "wall_s": round(time.perf_counter() - t, 1),
        "inertia_rel_error": rel(fitted.crank.inertia, c.inertia),
        "total_inertia_rel_error": total(fitted) / total(spec) - 1.0,
        "start_total_inertia_rel_error": total(start) / total(spec) - 1.0,
        "summary": report.summary() if hasattr(report, "summary") else str(report),
    }


def record(res_i, tooth_time, pitch):
    x = es.speed_signal(
        tooth_time, acquisition_rate_hz=ACQ, decimation=DEC, cycle_alpha=0.0, pitch_error_deg=pitch
    )
    y = es.pressure_signal(res_i, acquisition_rate_hz=ACQ, decimation=DEC)
    xx, yy, t0 = es.aligned_record(x, y)
    d = np.asarray(res_i.cycle_duration_s, np.float64)
    starts = np.concatenate([[0.0], np.cumsum(d)[:-1]])
    t_grid = (starts[:, None] + np.asarray(res_i.time, np.float64)).ravel()
    a_grid = (
        np.asarray(res_i.crank_angle_deg)[None, :] + 720.0 * np.arange(d.size)[:, None]
    ).ravel()
    return xx, yy, np.interp(t0 + np.arange(xx.size) / RATE, t_grid, a_grid), t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    start = time.perf_counter()
    seconds, split_s, k = (10.0, (1.0, 5.5, 6.0, 10.0), 720)
    speeds = (1800.0, 2400.0, 3000.0)
    if args.quick:
        seconds, split_s, k, speeds = 4.0, (0.5, 2.5, 3.0, 4.0), 360, (2400.0,)
    with open(os.path.join(HERE, "results", "tdnn_protocol.json")) as f:
        proto = json.load(f)["states"]
    fuel = {
        s["speed_rpm"]: s["fuel_mass_mg"] for s in proto if abs(s["bmep_target_bar"] - 1.83) < 1e-6
    }
    spec = je.presets.get("changfa-186f")
    spec_id, crank_info = identified_spec(spec, fuel[1800.0])
    print("crank", crank_info["total_inertia_rel_error"], f"[{time.perf_counter() - start:.0f} s]")
    ops = je.OperatingPoint(
        speed_rpm=jnp.asarray(speeds), fuel_mass_mg=jnp.asarray([fuel[s] for s in speeds])
    )
    n_cycles = int(math.ceil((seconds + 0.2) * max(speeds) / 120.0)) + 2
    run = jax.jit(
        jax.vmap(
            lambda o, key: je.simulate(
                spec, o, n_cycles=n_cycles, key=key, step_deg=0.5, output_step_deg=0.5
            )
        )
    )
    res = run(ops, jax.random.split(jax.random.key(2021), len(speeds)))
    jax.block_until_ready(res.pressure)
    rng = np.random.default_rng(7)
    pitch_true = NOISE["pitch_error_std_deg"] * rng.standard_normal(58)
    wheel = je.sensors.ToothedWheel("60-2", offset_deg=-84.0, pitch_error_deg=pitch_true)
    g = spec.geometry
    volume = np.asarray(
        je.kinematics.volume(
            -360.0 + np.arange(720.0),
            bore=g.bore,
            stroke=g.stroke,
            conrod=g.conrod,
            compression_ratio=g.compression_ratio,
            pin_offset=g.pin_offset,
        )
    )
    out_states = []
    for i, sp in enumerate(speeds):
        res_i = jax.tree.map(lambda a: a[i], res)
        tt = je.sensors.toothed_wheel(
            res_i,
            wheel,
            timer_hz=NOISE["timer_hz"],
            jitter_s=NOISE["jitter_s"],
            key=jax.random.key(200 + i),
        )
        t_edges = np.asarray(tt.tooth_time)
        t_edges = t_edges[np.isfinite(t_edges)]
        learned = je.sensors.learn_pitch_errors(
            t_edges[t_edges < split_s[2]], "60-2", ripple_orders=(0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
        ).error_deg
        row = {
            "speed_rpm": sp,
            "fuel_mass_mg": fuel[sp],
            "learned_pitch_corr": float(np.corrcoef(learned, pitch_true)[0, 1]),
        }
        for case, pe in (
            ("true_pitch", pitch_true),
            ("learned_pitch", learned),
            ("no_pitch", None),
        ):
            x, y, ang, t0 = record(res_i, t_edges, pe)
            i_ = lambda s: int(round((s - t0) * RATE))
            lrn = slice(i_(split_s[0]), i_(split_s[1]))
            val = slice(i_(split_s[1]), i_(split_s[2]))
            te = slice(i_(split_s[2]), i_(split_s[3]))
            t = time.perf_counter()
            model, info = fit.self_supervised_tdnn(
                spec_id,
                [(x[lrn], ang[lrn])],
                k,
                val_records=[(x[val], ang[val])],
                rate_hz=RATE,
                cycle_alpha=0.0,
            )
            row[case] = {
                "fit_s": time.perf_counter() - t,
                **info,
                **{
                    key: v
                    for key, v in scores(model, (x[te], y[te], ang[te]), volume).items()
                    if key not in ("msc", "cumulative_power", "dpdt_example")
                },
            }
            r = row[case]
            print(
                f"{sp:.0f} rpm {case}: R2 {r['r2']:.4f} Pmax {r['pmax_error_pct']:.1f} % "
                f"({r['pmax_bias_pct']:+.1f}) Ploc {r['ploc_error_deg']:.2f} deg "
                f"[{time.perf_counter() - start:.0f} s]"
            )
        out_states.append(row)
    out = {
        "benchmark": "tdnn_self_supervised",
        "quick": args.quick,
        "engine": "changfa-186f",
        "noise": NOISE,
        "n_delays": k,
        "split_s": split_s,
        "cycle_alpha": 0.0,
        "crank": crank_info,
        "states": out_states,
        "wall_s": time.perf_counter() - start,
    }
    name = "tdnn_self_supervised_quick" if args.quick else "tdnn_self_supervised"
    path = os.path.join(HERE, "results", f"{name}.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
