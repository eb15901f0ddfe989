"""Paper 002's protocol on simulated dmb-i4: the MFB50 virtual sensor from crank speed alone.

About 141 operating points x 50 cycles (Latin hypercube over speed x intake pressure x spark
advance, VIS alternating on/off, a small misfire rate); labels from Rassweiler-Whitrow on the
transducer-recorded, pegged pressure; the crank spec identified by `fit.identify_crank` from a
few training points (started from a perturbed spec); the synthetic torque (flexible and rigid);
LOLIMOT trained on ~30 % of the operating points, tested on the other ~70 %. Two cases: cylinder 1
with the 1 deg optical encoder at the free end (the paper's), every cylinder with the flywheel's
60-2 wheel (ours). Writes benchmarks/results/lolimot_protocol.json and .png (Table 2 and Fig. 11
analogues).

    python benchmarks/lolimot_protocol.py            # the whole protocol, one command
    python benchmarks/lolimot_protocol.py --quick    # 24 points x 30 cycles, for a smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import estimators as es
import fit
import jaxengine as je
from estimators.mfb50.data import BENCH_TRANSDUCER
from estimators.mfb50.lolimot import MAHALANOBIS_MARGIN


HERE = os.path.dirname(os.path.abspath(__file__))
M_GRID = (2, 3, 4, 5, 6, 7)
SIGMA_GRID = (0.2, 0.24, 0.3, 0.4, 0.5)
WHEEL_TIMER_HZ = (
    10e6  # a modern ECU capture timer (the 1 MHz dataset default of `jaxengine simulate`)
)
CUTOFF_ORDER = 5.0  # regularisation of the synthetic torque (engine orders); see CUTOFF_CHOICE
CUTOFF_CHOICE = (
    "chosen beforehand on the validation points (M = 5, torque per bar, best sigma_L and train "
    "average, identified crank, seed 0), flexible variant, sigma MA14 encoder / wheel: cut-off "
    "40: 0.72 / 0.46 (true crank), 20: 0.36 / 0.46, 12: 0.31 / 0.44, 8: 0.27 / 0.43, "
    "5: 0.24 / 0.42 deg; the MFB50 information sits in the low orders of the speed"
)
DROP = 13  # first cycles dropped from the score (the moving average is filling)
FT_ANCHOR = 1.0  # fine-tuning: weight of the pull back to the constructed model


def mbt_spark_deg(speed_rpm, intake_pressure_bar, vis):
    """Spark advance (deg bTDC) that puts the mean MFB50 of dmb-i4 near 9 deg aTDC (Bargende's
    optimum, paper 002): a quadratic fitted to a spark sweep of the simulator (residual 0.24 deg),
    the base calibration a bench map would hold."""
    s, p = np.asarray(speed_rpm) / 1000.0, np.asarray(intake_pressure_bar)
    mfb50_at_zero = (
        29.096
        + 11.878 * s
        - 19.455 * p
        - 2.961 * np.asarray(vis)
        - 1.09 * s**2
        + 8.537 * p**2
        - 1.523 * s * p
    )
    return (mfb50_at_zero - 9.0) / 0.987


def design(n_ops, seed):
    """Latin hypercube over speed, intake pressure and the spark offset from the MBT-like
    calibration (+-6 deg); VIS alternating on/off."""
    rng = np.random.default_rng(seed)
    u = rng.permuted(np.tile(np.arange(n_ops), (3, 1)), axis=1).T + rng.random((n_ops, 3))
    u = u / n_ops
    speed = 1200.0 + 1800.0 * u[:, 0]
    pressure = 0.4 + 0.6 * u[:, 1]
    vis = (np.arange(n_ops) % 2).astype(float)
    spark = mbt_spark_deg(speed, pressure, vis) + 12.0 * (u[:, 2] - 0.5)
    return dict(speed_rpm=speed, intake_pressure_bar=pressure, spark_advance_deg=spark, vis=vis)


def simulate(spec, d, n_cycles, seed, chunk=48):
    """Simulate in chunks; keep what the sensor and the labels need (numpy)."""
    n = d["speed_rpm"].size
    sim = jax.jit(jax.vmap(lambda o, k: je.simulate(spec, o, n_cycles=n_cycles, key=k)))
    out = {k: [] for k in ("enc", "enc_mis", "wheel", "wheel_mis", "label", "truth", "true_mis")}
    t_sim = t_sens = 0.0
    for start in range(0, n, chunk):
        idx = np.arange(start, min(start + chunk, n))
        pad = np.concatenate([idx, np.full(chunk - idx.size, idx[-1])])  # one compiled shape
        ops = je.OperatingPoint(
            **{k: jnp.asarray(v[pad]) for k, v in d.items()}, misfire_rate=0.005
        )
        keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(seed), i))(jnp.asarray(pad))
        t0 = time.perf_counter()
        res = jax.block_until_ready(sim(ops, keys))
        res = jax.tree_util.tree_map(lambda x: np.asarray(x)[: idx.size], res)
        t1 = time.perf_counter()
        w, m = es.measured_speed(res, spec, "encoder")
        out["enc"].append(w)
        out["enc_mis"].append(m)
        w, m = es.measured_speed(res, spec, "wheel", timer_hz=WHEEL_TIMER_HZ)
        out["wheel"].append(w)
        out["wheel_mis"].append(m)
        out["label"].append(
            es.bench_mfb50(res, key=jax.random.fold_in(jax.random.key(seed + 1), start))
        )
        out["truth"].append(np.asarray(res.mfb50_deg))
        out["true_mis"].append(np.asarray(res.misfire))
        t_sim += t1 - t0
        t_sens += time.perf_counter() - t1
        print(
            f"  simulated {idx[-1] + 1}/{n} points ({t_sim:.0f} s sim, {t_sens:.0f} s sensors)",
            flush=True,
        )
    return {k: np.concatenate(v) for k, v in out.items()}, t_sim, t_sens


def identify(spec, d, train_idx, seed, use_true=False):
    """The crank spec for the synthetic torque: fit.identify_crank from a perturbed start on a
    few training points (both speed signals), or the true spec (`use_true`, a check of the rest)."""
    if use_true:
        return spec, {"source": "the simulator's true crank spec (--true-crank)"}
    c = spec.crank
    start = jax.tree_util.tree_map(lambda x: x, spec)
    import equinox as eqx

    start = eqx.tree_at(
        lambda s: (s.crank.inertia, s.crank.stiffness, s.crank.damping),
        spec,
        (c.inertia * 1.25, c.stiffness * 0.8, c.damping * 1.5),
    )
    pick = train_idx[np.argsort(d["speed_rpm"][train_idx])][:: max(1, train_idx.size // 2)][:2]
    ops = je.OperatingPoint(**{k: jnp.asarray(v[pick]) for k, v in d.items()})
    keys = jax.random.split(jax.random.key(seed + 7), pick.size)
    res = jax.vmap(lambda o, k: je.simulate(spec, o, n_cycles=2, key=k, output_step_deg=0.5))(
        ops, keys
    )
    t0 = time.perf_counter()
    fitted, report = fit.identify_crank(start, res, substeps=1)
    rel = lambda a, b: (np.asarray(a) / np.asarray(b) - 1.0).round(4).tolist()
    return fitted, {
        "source": "fit.identify_crank (start: inertias x1.25, stiffnesses x0.8, dampings x1.5)",
        "ops": pick.tolist(),
        "wall_s": round(time.perf_counter() - t0, 1),
        "inertia_rel_error": rel(fitted.crank.inertia, c.inertia),
        "stiffness_rel_error": rel(fitted.crank.stiffness, c.stiffness),
        "damping_rel_error": rel(fitted.crank.damping, c.damping),
        "summary": report.summary() if hasattr(report, "summary") else str(report),
    }


def inputs(spec, omega, d, sensor, variant):
    """[n_ops, C, n_cyl, 15] LOLIMOT inputs for every operating point: (the paper's, N m; the
    torque divided by the intake pressure, N m / bar)."""
    mass = spec.crank.encoder_mass if sensor == "encoder" else spec.crank.sensor_mass
    xs, xb = [], []
    for i in range(omega.shape[0]):
        ts = es.synthetic_torque(
            spec, omega[i], sensor_mass=mass, variant=variant, cutoff_order=CUTOFF_ORDER
        )
        p = d["intake_pressure_bar"][i]
        xs.append(es.lolimot_inputs(ts.windows, omega[i], p))
        xb.append(es.lolimot_inputs(ts.windows, omega[i], p, torque_per_bar=True))
    return np.stack(xs), np.stack(xb)


def score(pred, label, n=14):
    """MA14(pred) - MA14(label) per op and cylinder, first DROP cycles dropped; raw error; the
    MA14 error split into the per-point bias (sd over points and cylinders of its mean) and the
    scatter within a point."""
    ma_p = es.moving_average_nan(pred, n, axis=1)
    ma_l = es.moving_average_nan(label, n, axis=1)
    e2 = (ma_p - ma_l)[:, DROP:]
    with np.errstate(invalid="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            bias = np.nanmean(e2, axis=1, keepdims=True)
    e = e2[np.isfinite(e2)]
    within = (e2 - bias)[np.isfinite(e2 - bias)]
    raw = (pred - label)[np.isfinite(pred - label)]
    return {
        "sigma_ma14_deg": float(np.std(e, ddof=1)),
        "mean_ma14_deg": float(np.mean(e)),
        "sigma_raw_deg": float(np.std(raw, ddof=1)),
        "mean_raw_deg": float(np.mean(raw)),
        "per_point_bias_sd_deg": float(np.nanstd(bias)),
        "within_point_sd_deg": float(np.std(within)),
        "n_ma14": int(e.size),
        "n_raw": int(raw.size),
    }


def ridge_reference(xtr, ytr, xte, lo, hi, alpha=1e-5):
    """Linear least squares (tiny ridge) on the same mapped inputs: how much the inputs say
    linearly (the reference a LOLIMOT must beat)."""
    feat = lambda z: np.c_[np.ones(len(z)), 2.0 * (z - lo) / (hi - lo) - 1.0]
    a = feat(xtr)
    w = np.linalg.solve(a.T @ a + alpha * len(ytr) * np.eye(a.shape[1]), a.T @ ytr)
    return feat(xte) @ w


def map_features(d, idx):
    """Quadratic features of what an engine map is indexed by: speed, intake pressure, spark
    advance and the VIS flag of each operating point."""
    z = np.c_[
        d["speed_rpm"][idx] / 1000.0,
        d["intake_pressure_bar"][idx],
        d["spark_advance_deg"][idx] / 10.0,
    ]
    quad = [z[:, i] * z[:, j] for i in range(3) for j in range(i, 3)]
    return np.c_[np.ones(len(idx)), z, d["vis"][idx], np.stack(quad, axis=1)]


def map_reference(d, label, train_idx, test_idx, valid):
    """B1 for MFB50: a quadratic map of the training points' per-cycle labels over speed, load,
    spark and VIS, read at each test point (one value for all its cycles): what a calibration
    engineer's map gives without any sensor. Returns [n_test, n_cycles, n_cyl]."""
    n_cyc, n_cyl = label.shape[1:]
    a = np.repeat(map_features(d, train_idx), n_cyc * n_cyl, axis=0)
    y = label[train_idx].reshape(-1)
    ok = valid[train_idx].reshape(-1) & np.isfinite(y)
    w, *_ = np.linalg.lstsq(a[ok], y[ok], rcond=None)
    per_point = map_features(d, test_idx) @ w
    return np.broadcast_to(per_point[:, None, None], (len(test_idx), n_cyc, n_cyl)).copy()


def skill(pred, label):
    """Cycle-resolved skill of MFB50: the correlation of the predicted and labelled per-cycle
    deviations from each test point's mean (0 for a map, which knows only the point)."""
    flat_p, flat_l = (np.moveaxis(a, 1, -1).reshape(-1, a.shape[1]) for a in (pred, label))
    record = np.repeat(np.arange(flat_p.shape[0]), flat_p.shape[1])
    return es.cycle_skill(flat_l.ravel(), flat_p.ravel(), record)


def predict(model, x, keep):
    y = np.full(x.shape[:-1], np.nan)
    far = np.zeros(x.shape[:-1], bool)
    y[keep] = np.asarray(model(x[keep]))
    far[keep] = np.asarray(model.out_of_region(x[keep]))
    return y, far


TRAIN_AVERAGES = (1, 4)  # n-cycle averages of the training samples (fit.cycle_averaged)


def run_case(name, x, x_paper, label, truth, misfire, train_idx, test_idx, val_idx, cyl, d):
    """Table 2, the M=5 model with fine-tuning, and the per-cycle errors of the test set.
    `x`: the inputs used (torque per bar); `x_paper`: the paper's raw N m (reference row)."""
    x, x_paper, label, truth, misfire = (a[:, :, cyl] for a in (x, x_paper, label, truth, misfire))
    feat_ok = np.all(np.isfinite(x), axis=-1) & ~misfire
    train_ok = feat_ok & np.isfinite(label)
    fit_idx = np.setdiff1d(train_idx, val_idx)

    def samples(xx, idx, n):
        return fit.cycle_averaged(xx[idx], label[idx], train_ok[idx], n)

    def choose(xx):
        """(sigma_L, train average) of the M = 5 model on the validation points (held out of
        the training points, never the test set), built on the rest."""
        lo_, hi_ = (f(xx[train_idx][train_ok[train_idx]], axis=0) for f in (np.min, np.max))
        scores = {}
        for n in TRAIN_AVERAGES:
            xs, ys = samples(xx, fit_idx, n)
            for s in SIGMA_GRID:
                m_s, _ = fit.lolimot(xs, ys, n_models=5, sigma=s, input_range=(lo_, hi_))
                pv, _ = predict(m_s, xx[val_idx], feat_ok[val_idx])
                scores[f"sigma_L={s},train_average={n}"] = (
                    score(pv, label[val_idx])["sigma_ma14_deg"],
                    s,
                    n,
                )
        best = min(scores.values())
        return best[1], best[2], {k: v[0] for k, v in scores.items()}, (lo_, hi_)

    t0 = time.perf_counter()
    best_s, best_n, val_scores, (lo, hi) = choose(x)
    xall, yall = samples(x, train_idx, best_n)
    xtr, ytr = samples(x, fit_idx, best_n)
    xva, yva = samples(x, val_idx, 1)
    table = {}
    for m in M_GRID:
        for s in SIGMA_GRID:
            model, _ = fit.lolimot(
                xall, yall, n_models=m, sigma=s, input_range=(lo, hi), input_names=es.INPUT_NAMES
            )
            pred, _ = predict(model, x[test_idx], feat_ok[test_idx])
            table[f"M={m},sigma_L={s}"] = score(pred, label[test_idx])
    t_table = time.perf_counter() - t0
    # The M = 5 model on every training point with the validated sigma_L and train average;
    # fine-tuned on the fit points with the validation points held out (early stopping).
    model5, rep5 = fit.lolimot(
        xall, yall, n_models=5, sigma=best_s, input_range=(lo, hi), input_names=es.INPUT_NAMES
    )
    m5_fit, _ = fit.lolimot(
        xtr, ytr, n_models=5, sigma=best_s, input_range=(lo, hi), input_names=es.INPUT_NAMES
    )
    tuned, trep = fit.fine_tune_lolimot(
        m5_fit,
        xtr,
        ytr,
        val=(xva, yva),
        steps=3000,
        learning_rate=1e-3,
        patience=10,
        anchor=FT_ANCHOR,
    )
    pred5, far5 = predict(model5, x[test_idx], feat_ok[test_idx])
    pred_f, _ = predict(m5_fit, x[test_idx], feat_ok[test_idx])
    pred_t, _ = predict(tuned, x[test_idx], feat_ok[test_idx])
    per_cyl = {
        f"cyl{c + 1}": score(pred5[:, :, [k]], label[test_idx][:, :, [k]])
        for k, c in enumerate(cyl)
    }
    # References: the paper's raw inputs (the same sigma_L and train average; and trained per
    # cycle, the paper's set-up), a linear model on the inputs used
    s_p, n_p = best_s, best_n
    lo_p, hi_p = (f(x_paper[train_idx][train_ok[train_idx]], axis=0) for f in (np.min, np.max))
    m_paper, _ = fit.lolimot(
        *samples(x_paper, train_idx, n_p), n_models=5, sigma=s_p, input_range=(lo_p, hi_p)
    )
    pred_p, _ = predict(m_paper, x_paper[test_idx], feat_ok[test_idx])
    m_paper1, _ = fit.lolimot(
        *samples(x_paper, train_idx, 1), n_models=5, sigma=s_p, input_range=(lo_p, hi_p)
    )
    pred_p1, _ = predict(m_paper1, x_paper[test_idx], feat_ok[test_idx])
    b1 = map_reference(d, label, train_idx, test_idx, train_ok)
    b1[~feat_ok[test_idx]] = np.nan  # the same cycles as the model is scored on
    lin = np.full(pred5.shape, np.nan)
    keep = feat_ok[test_idx]
    lin[keep] = ridge_reference(xall, yall, x[test_idx][keep], lo, hi)
    # Out of region on the in-range test cycles: the rule as built, and the plain product of
    # 15 Gaussians it replaced
    xt = x[test_idx][keep]
    plain = np.max(np.asarray(model5.log_psi(xt)), axis=-1) < -4.5
    box = np.any(np.abs(np.asarray(model5.mapped(xt))) > 1.05, axis=-1)
    return (
        {
            "case": name,
            "inputs": "13 T_synth / p_im (N m / bar) + mean rpm + p_im, mapped to [-1, 1]",
            "table2": table,
            "table2_train_average": best_n,
            "table2_wall_s": round(t_table, 1),
            "m5_sigma_L": best_s,
            "m5_train_average": best_n,
            "m5_validation_sigma_ma14": val_scores,
            "m5_constructed": score(pred5, label[test_idx]),
            "m5_constructed_vs_truth": score(pred5, truth[test_idx]),
            "m5_fit_points_only": score(pred_f, label[test_idx]),
            "m5_fine_tuned": score(pred_t, label[test_idx]),
            "label_vs_truth": score(label[test_idx], truth[test_idx]),
            "m5_constructed_per_cylinder": per_cyl,
            "paper_inputs_m5": {
                "sigma_L": s_p,
                "train_average": n_p,
                "score": score(pred_p, label[test_idx]),
                "per_cycle_training (the paper's set-up)": score(pred_p1, label[test_idx]),
            },
            "linear_reference": score(lin, label[test_idx]),
            "map_baseline_B1": score(b1, label[test_idx]),
            "cycle_skill_mfb50": {
                "m5_constructed": skill(pred5, label[test_idx]),
                "m5_fine_tuned": skill(pred_t, label[test_idx]),
                "map_baseline_B1": skill(b1, label[test_idx]),
            },
            "fine_tune": trep.summary(),
            "fine_tune_anchor": FT_ANCHOR,
            "out_of_region_share_test": float(np.mean(np.asarray(far5))),
            "out_of_region_share_test_parts": {
                "validity_floor_split_inputs": float(
                    np.mean(np.max(np.asarray(model5.log_psi_split(xt)), axis=-1) < -4.5)
                ),
                "mapped_box": float(np.mean(box)),
                "mahalanobis": float(
                    np.mean(
                        np.asarray(model5.mahalanobis2(xt))
                        > MAHALANOBIS_MARGIN * float(model5.train_d2_max)
                    )
                ),
                "plain_15d_validity_floor_replaced": float(np.mean(plain)),
            },
            "n_split_inputs": len(model5.split_inputs),
            "n_train_samples": int(yall.size),
            "misfire_filtered_test": int(np.sum(misfire[test_idx])),
        },
        (pred5, label[test_idx]),
        model5,
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--ops", type=int, default=141)
    ap.add_argument("--cycles", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--true-crank",
        action="store_true",
        help="the simulator's crank spec instead of identify_crank (a check of the rest)",
    )
    args = ap.parse_args()
    n_ops, n_cycles = (24, 30) if args.quick else (args.ops, args.cycles)
    t_start = time.perf_counter()
    spec = je.presets.get("dmb-i4")
    d = design(n_ops, args.seed)
    rng = np.random.default_rng(args.seed)
    perm = rng.permutation(n_ops)
    n_train = int(round(0.3 * n_ops))
    train_idx, test_idx = np.sort(perm[:n_train]), np.sort(perm[n_train:])
    val_idx = np.sort(perm[: max(2, n_train // 5)])
    print(f"{n_ops} points x {n_cycles} cycles; train {train_idx.size}, test {test_idx.size}")

    data, t_sim, t_sens = simulate(spec, d, n_cycles, args.seed)
    t0 = time.perf_counter()
    crank_spec, ident = identify(spec, d, train_idx, args.seed, args.true_crank)
    t_ident = time.perf_counter() - t0
    print("crank:", ident["source"], flush=True)

    results, figs = {}, {}
    t0 = time.perf_counter()
    feats = {}
    for sensor, key in (("encoder", "enc"), ("wheel", "wheel")):
        for variant in ("flexible", "rigid"):
            feats[sensor, variant] = inputs(crank_spec, data[key], d, sensor, variant)
            print(
                f"  synthetic torque {sensor} {variant}: {time.perf_counter() - t0:.0f} s",
                flush=True,
            )
    t_feat = time.perf_counter() - t0
    t0 = time.perf_counter()
    for sensor, key, cyl in (("encoder", "enc", [0]), ("wheel", "wheel", [0, 1, 2, 3])):
        for variant in ("flexible", "rigid"):
            name = f"{sensor}_{variant}"
            x_paper, x_bar = feats[sensor, variant]
            r, fig, _ = run_case(
                name,
                x_bar,
                x_paper,
                data["label"],
                data["truth"],
                data[key + "_mis"],
                train_idx,
                test_idx,
                val_idx,
                cyl,
                d,
            )
            results[name] = r
            figs[name] = fig
            c5 = r["m5_constructed"]
            print(
                f"{name}: M=5 sigma_L={r['m5_sigma_L']} train_average="
                f"{r['m5_train_average']} (validation): {c5['sigma_ma14_deg']:.3f} deg (mean "
                f"{c5['mean_ma14_deg']:+.3f}, bias sd {c5['per_point_bias_sd_deg']:.3f}, "
                f"within {c5['within_point_sd_deg']:.3f}), raw {c5['sigma_raw_deg']:.3f}; "
                f"fine-tuned {r['m5_fine_tuned']['sigma_ma14_deg']:.3f}; paper inputs "
                f"{r['paper_inputs_m5']['score']['sigma_ma14_deg']:.3f}; linear "
                f"{r['linear_reference']['sigma_ma14_deg']:.3f}; map (B1) "
                f"{r['map_baseline_B1']['sigma_ma14_deg']:.3f}; skill "
                f"{r['cycle_skill_mfb50']['m5_constructed']:.2f}; out of region "
                f"{r['out_of_region_share_test']:.3f}",
                flush=True,
            )
    t_fit = time.perf_counter() - t0
    total = time.perf_counter() - t_start

    true_mis = data["true_mis"].astype(bool)
    out = {
        "protocol": {
            "n_ops": n_ops,
            "n_cycles": n_cycles,
            "n_train_ops": int(train_idx.size),
            "n_test_ops": int(test_idx.size),
            "speed_rpm": [1200, 3000],
            "intake_pressure_bar": [0.4, 1.0],
            "spark_advance_deg": "MBT-like calibration (MFB50 ~9 deg) +- 6 deg",
            "vis": "alternating 0/1",
            "misfire_rate": 0.005,
            "labels": "R&W of je.sensors.PressureTransducer pressure "
            f"{BENCH_TRANSDUCER}, polytropic pegging n=1.32",
            "encoder": "1 deg lines on the free end (mass 0), 80 MHz counter",
            "wheel": f"60-2 on the flywheel (mass 5), {WHEEL_TIMER_HZ / 1e6:g} MHz ECU timer",
            "synthetic_torque_cutoff_order": CUTOFF_ORDER,
            "cutoff_choice": CUTOFF_CHOICE,
            "score": "MA14(pred) - MA14(label) per op and cylinder, first 13 cycles "
            "dropped; raw = pred - label per cycle",
        },
        "crank_identification": ident,
        "misfire_filter": {
            f"{s}_detected_of_true": [
                int(np.sum(data[k + "_mis"] & true_mis)),
                int(np.sum(true_mis)),
            ]
            for s, k in (("encoder", "enc"), ("wheel", "wheel"))
        }
        | {
            f"{s}_false_alarms": int(np.sum(data[k + "_mis"] & ~true_mis))
            for s, k in (("encoder", "enc"), ("wheel", "wheel"))
        },
        "results": results,
        "targets": {
            "sigma_ma14_m5_deg<=0.30 (constructed on all training points; on the fit "
            "points only; that one fine-tuned)": {
                k: [
                    results[k][f]["sigma_ma14_deg"]
                    for f in ("m5_constructed", "m5_fit_points_only", "m5_fine_tuned")
                ]
                for k in results
            },
            "abs_mean_ma14_deg<=0.1 (same three)": {
                k: [
                    results[k][f]["mean_ma14_deg"]
                    for f in ("m5_constructed", "m5_fit_points_only", "m5_fine_tuned")
                ]
                for k in results
            },
            "beside: the map baseline B1, sigma MA14 (deg)": {
                k: results[k]["map_baseline_B1"]["sigma_ma14_deg"] for k in results
            },
            "total_wall_s<900": round(total, 1),
        },
        "wall_s": {
            "total": round(total, 1),
            "simulate": round(t_sim, 1),
            "sensors_and_labels": round(t_sens, 1),
            "identify_crank": round(t_ident, 1),
            "synthetic_torque": round(t_feat, 1),
            "lolimot_table_and_tuning": round(t_fit, 1),
        },
        "versions": {"jax": jax.__version__, "device": str(jax.devices()[0])},
        "load_average_at_end": os.getloadavg(),
    }
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    stem = "lolimot_protocol_quick" if args.quick else "lolimot_protocol"
    stem += "_true_crank" if args.true_crank else ""
    with open(os.path.join(HERE, "results", stem + ".json"), "w") as f:
        json.dump(out, f, indent=1)
    plot(results, figs, os.path.join(HERE, "results", stem + ".png"))
    print(f"total {total:.0f} s -> benchmarks/results/{stem}.json/.png")


def plot(results, figs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(2, len(names), figsize=(4.5 * len(names), 7.5))
    for j, name in enumerate(names):
        r = results[name]
        tab = np.array(
            [
                [r["table2"][f"M={m},sigma_L={s}"]["sigma_ma14_deg"] for s in SIGMA_GRID]
                for m in M_GRID
            ]
        )
        ax = axes[0, j]
        im = ax.imshow(tab, cmap="viridis_r", aspect="auto")
        for a in range(tab.shape[0]):
            for b in range(tab.shape[1]):
                ax.text(b, a, f"{tab[a, b]:.3f}", ha="center", va="center", fontsize=7, color="w")
        ax.set_xticks(range(len(SIGMA_GRID)), [str(s) for s in SIGMA_GRID])
        ax.set_yticks(range(len(M_GRID)), [str(m) for m in M_GRID])
        ax.set_xlabel("sigma_L")
        ax.set_ylabel("M")
        ax.set_title(f"{name}: sigma of MA14 error (deg)", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.04)
        pred, label = figs[name]
        e = es.moving_average_nan(pred, 14, axis=1) - es.moving_average_nan(label, 14, axis=1)
        e = e[:, DROP:].transpose(0, 2, 1).reshape(-1)
        raw = (pred - label)[:, DROP:].transpose(0, 2, 1).reshape(-1)
        ax = axes[1, j]
        ax.plot(raw, ".", ms=1, color="0.7", label="raw")
        ax.plot(e, ".", ms=1.5, color="C0", label="MA14")
        ax.set_ylim(-4, 4)
        ax.set_xlabel("test cycle (op, cylinder, cycle)")
        ax.set_ylabel("MFB50 error (deg)")
        ax.set_title(f"Fig. 11 analogue, M=5, sigma_L={r['m5_sigma_L']} (as built)", fontsize=9)
        ax.legend(markerscale=6, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
