"""Misfire detection from the crank speed alone on the real genset records and on simulated
misfires of its twin, against trivial baselines, on the same cycles.

    python benchmarks/misfire_real.py        # -> benchmarks/results/misfire_real.json

Real records: the genset recordings of `tue-4gb10` imported as `jaxengine import` does (engine
geometry only). A record's verdict is the import's, from its pressure (motored: no
combustion). Records are grouped by folder, load and verdict; in each group the last repeat is
the test record and the others train (a group of one record is test only). The detector's
threshold (`estimators.misfire.expansion`) is learnt on the training records alone, fired and
motored; detection is scored on the motored test cycles, false alarms on the fired test cycles.

Twin: `genset-196` at 3000 rpm and four intake pressures (the load) with the misfire
probability raised to `MISFIRE_RATE` (30 % of misfires partial: the burn stops at 20-80 % of
the charge), through the same sensor path: the 60-2 wheel's edge times, interpolated at the
crank-angle grid, give each cycle's score. Two thresholds are scored on the test runs (other
seeds): the one learnt on the real training records, applied unchanged, and one learnt on
simulated training runs (fired and complete misfires). On the real records the threshold learnt
without the motored training record (midway between the lowest fired score and zero) is scored
too.

Baselines: "always fired" (no detection, no false alarm) and a threshold on the cycle's
mean-speed drop (first against last 90 deg of the cycle, `speed_drop_score`), learnt by the same
training cycles (the threshold with the fewest training errors: the midpoint rule cannot place
it where the drop does not separate the training cycles).
"""

import json
import os
import platform
import sys
import time
from collections import defaultdict
from pathlib import Path

import jax
import numpy as np


sys.path.insert(0, str(Path(__file__).resolve().parent))
from import_real import DATA, state_of  # noqa: E402
from real_split import repeat_number  # noqa: E402

import jaxengine as je  # noqa: E402
from estimators.misfire.expansion import (  # noqa: E402
    expansion_score,
    expansion_threshold,
    grid_times_from_edges,
    speed_drop_score,
)
from jaxengine.recording import engine_for_recording, import_recordings  # noqa: E402


ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results" / "misfire_real.json"
FIGURE = ROOT / "benchmarks" / "results" / "misfire_real.png"
MISFIRE_RATE = 0.15
INTAKE_BAR = (0.5, 0.65, 0.8, 0.95)
N_CYCLES = 60
TRAIN_SEEDS, TEST_SEEDS = (11,), tuple(range(12, 32))  # 20 test runs: 95 % bounds of 99 % and 0.1 %


def _bounds(k: int, n: int) -> tuple[float | None, float | None]:
    """Clopper-Pearson 95 % interval of a rate of k in n (two-sided)."""
    from scipy.stats import beta

    if n == 0:
        return None, None
    lo = 0.0 if k == 0 else float(beta.ppf(0.025, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(0.975, k + 1, n - k))
    return lo, hi


def _rates(flag, truth) -> dict:
    """Detection rate on `truth` cycles and false-alarm rate on the others, with counts and
    their 95 % intervals (few cycles bound a rate loosely)."""
    flag, truth = np.asarray(flag, bool), np.asarray(truth, bool)
    n_m, n_f = int(truth.sum()), int((~truth).sum())
    det, fa = int((flag & truth).sum()), int((flag & ~truth).sum())
    return {
        "misfire_cycles": n_m,
        "detected": det,
        "detection_rate": det / n_m if n_m else None,
        "fired_cycles": n_f,
        "false_alarms": fa,
        "false_alarm_rate": fa / n_f if n_f else None,
        "detection_rate_95": _bounds(det, n_m),
        "false_alarm_rate_95": _bounds(fa, n_f),
    }


def best_threshold(fired, misfire) -> float:
    """The baseline's threshold: of the midpoints between sorted training scores, the one with
    the fewest training errors (misses plus false alarms; the lowest such, at a tie)."""
    f = np.asarray(fired, np.float64)
    m = np.asarray(misfire, np.float64)
    v = np.unique(np.concatenate([f, m]))
    cands = 0.5 * (v[1:] + v[:-1]) if v.size > 1 else v
    errors = [int((m >= c).sum() + (f < c).sum()) for c in cands]
    return float(cands[int(np.argmin(errors))])


def _scored(score, drop, truth, thr, base_thr) -> dict:
    return {
        "detector": _rates(score < thr, truth),
        "baseline_speed_drop": _rates(drop < base_thr, truth),
        "baseline_always_fired": _rates(np.zeros(np.shape(truth), bool), truth),
    }


def real_records():
    """Every imported record as a dict: file, group, verdict, per-cycle scores and IMEP."""
    spec = engine_for_recording(
        cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5
    )
    done, errors = import_recordings(sorted(DATA.rglob("*.gz")), spec)
    out = []
    for r in done:
        res = r.result
        th, t = np.asarray(res.crank_angle_deg), np.asarray(res.time)
        ok = np.asarray(res.cycle_valid, bool)
        s, d = expansion_score(th, t), speed_drop_score(th, t)
        ok &= np.isfinite(s) & np.isfinite(d)
        path = Path(r.info["file"])
        motored = bool(r.info["motored"])
        out.append(
            {
                "file": str(path.relative_to(DATA)),
                "group": state_of(path) + (" (motored)" if motored else ""),
                "motored": motored,
                "score": s[ok],
                "drop": d[ok],
                "imep_bar": np.asarray(res.imep_pa)[ok, 0] / 1e5,
                "rpm": float(np.nanmean(np.asarray(res.mean_speed_rpm)[ok])),
            }
        )
    return out, len(errors)


def split(records):
    groups = defaultdict(list)
    for r in records:
        groups[r["group"]].append(r)
    train, test = [], []
    for _, rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: repeat_number(r["file"]))
        train += rs[:-1]
        test.append(rs[-1])
    return train, test


def simulate_twin(seeds):
    """(score, drop, burn_limit) per cycle of `genset-196` runs with raised misfire rate."""
    spec = je.presets.get("genset-196")
    n = len(INTAKE_BAR)
    ops = je.OperatingPoint(
        speed_rpm=np.full(n, 3000.0),
        intake_pressure_bar=np.asarray(INTAKE_BAR),
        misfire_rate=np.full(n, MISFIRE_RATE),
    )
    sim = jax.jit(jax.vmap(lambda o, k: je.simulate(spec, o, n_cycles=N_CYCLES, key=k)))
    wheel = je.sensors.ToothedWheel("60-2")
    cols = defaultdict(list)
    for seed in seeds:
        res = sim(ops, jax.random.split(jax.random.key(seed), n))
        tt = je.sensors.toothed_wheel(res, wheel)
        th = np.asarray(res.crank_angle_deg)[0]
        for i in range(n):
            t = grid_times_from_edges(
                np.asarray(tt.tooth_time)[i], tt.tooth_angle_deg, tt.tooth_cycle, th
            )
            cols["score"].append(expansion_score(th, t))
            cols["drop"].append(speed_drop_score(th, t))
            cols["burn_limit"].append(np.asarray(res.wiebe.burn_limit)[i, :, 0])
            cols["intake_bar"].append(np.full(N_CYCLES, INTAKE_BAR[i]))
    return {k: np.concatenate(v) for k, v in cols.items()}


def twin_scores(sim, thr, base_thr) -> dict:
    ok = np.isfinite(sim["score"]) & np.isfinite(sim["drop"])
    bl = sim["burn_limit"][ok]
    s, d = sim["score"][ok], sim["drop"][ok]
    out = {"cycles": int(ok.sum()), "left_out_last_cycles": int((~ok).sum())}
    fired = bl == 1
    for name, m in (("complete", bl == 0), ("partial", (bl > 0) & (bl < 1))):
        keep = fired | m
        out[f"{name}_misfires"] = _scored(s[keep], d[keep], m[keep], thr, base_thr)
    partial = []
    for lo, hi in ((0.2, 0.4), (0.4, 0.6), (0.6, 0.8)):
        m = (bl >= lo) & (bl < hi)
        partial.append(
            {
                "burn_limit": [lo, hi],
                "cycles": int(m.sum()),
                "detected": int((s[m] < thr).sum()),
                "detected_speed_drop": int((d[m] < base_thr).sum()),
            }
        )
    out["partial_by_burn_limit"] = partial
    return out


def _provenance() -> dict:
    """The commit when the results were written and the library files that differed from it."""
    import subprocess

    git = lambda *a: subprocess.run(
        ["git", *a], capture_output=True, text=True, cwd=ROOT, check=False
    ).stdout.strip()
    changed = git("status", "--porcelain", "jaxengine", "estimators")
    return {"commit": git("rev-parse", "HEAD"), "library_files_uncommitted": changed.splitlines()}


def main() -> None:
    if not DATA.is_dir():
        raise SystemExit(f"the genset recordings are not at {DATA}")
    t0 = time.perf_counter()
    records, n_broken = real_records()
    t_import = time.perf_counter() - t0
    train, test = split(records)
    cat = lambda rs, k: np.concatenate([r[k] for r in rs]) if rs else np.zeros(0)
    tr_f = [r for r in train if not r["motored"]]
    tr_m = [r for r in train if r["motored"]]
    thr, facts = expansion_threshold(cat(tr_f, "score"), cat(tr_m, "score"))
    base_thr = best_threshold(cat(tr_f, "drop"), cat(tr_m, "drop"))
    truth = np.concatenate([np.full(r["score"].size, r["motored"]) for r in test])
    real = _scored(cat(test, "score"), cat(test, "drop"), truth, thr, base_thr)
    thr_fired, _ = expansion_threshold(cat(tr_f, "score"))  # no motored training record
    real["detector_fired_training_only"] = _rates(cat(test, "score") < thr_fired, truth)
    alarms = [
        {"file": r["file"], "cycle_score": float(s), "imep_bar": float(i)}
        for r in test
        if not r["motored"]
        for s, i in zip(r["score"], r["imep_bar"], strict=True)
        if s < thr
    ]
    per_test = [
        {
            "file": r["file"],
            "group": r["group"],
            "motored": r["motored"],
            "cycles": int(r["score"].size),
            "rpm": r["rpm"],
            "flagged": int((r["score"] < thr).sum()),
            "flagged_speed_drop": int((r["drop"] < base_thr).sum()),
            "score_min": float(r["score"].min()) if r["score"].size else None,
            "score_median": float(np.median(r["score"])) if r["score"].size else None,
        }
        for r in test
    ]
    t0 = time.perf_counter()
    sim_train, sim_test = simulate_twin(TRAIN_SEEDS), simulate_twin(TEST_SEEDS)
    t_sim = time.perf_counter() - t0
    bl = sim_train["burn_limit"]
    ok = np.isfinite(sim_train["score"]) & np.isfinite(sim_train["drop"])
    sim_thr, sim_facts = expansion_threshold(
        sim_train["score"][ok & (bl == 1)], sim_train["score"][ok & (bl == 0)]
    )
    sim_base_thr = best_threshold(
        sim_train["drop"][ok & (bl == 1)], sim_train["drop"][ok & (bl == 0)]
    )
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "provenance": _provenance(),
        "load_average": os.getloadavg()[0],
        "detector": "estimators.misfire.expansion (half width 45 deg)",
        "targets": {"detection_rate_min": 0.99, "false_alarm_rate_max": 0.001},
        "real": {
            "records_imported": len(records),
            "files_broken": n_broken,
            "train_records": len(train),
            "train_motored_records": len(tr_m),
            "test_records": len(test),
            "threshold": thr,
            "threshold_facts": facts,
            "threshold_fired_training_only": thr_fired,
            "baseline_threshold": base_thr,
            "test": real,
            "false_alarm_cycles": alarms,
            "test_records_detail": per_test,
        },
        "twin": {
            "preset": "genset-196",
            "speed_rpm": 3000.0,
            "intake_pressure_bar": list(INTAKE_BAR),
            "misfire_rate": MISFIRE_RATE,
            "cycles_per_run": N_CYCLES,
            "train_seeds": list(TRAIN_SEEDS),
            "test_seeds": list(TEST_SEEDS),
            "threshold_from_twin_training": sim_thr,
            "threshold_facts": sim_facts,
            "baseline_threshold_from_twin_training": sim_base_thr,
            "with_twin_threshold": twin_scores(sim_test, sim_thr, sim_base_thr),
            "with_real_threshold": twin_scores(sim_test, thr, base_thr),
        },
        "wall_s": {"import": t_import, "simulate": t_sim},
    }
    OUT.write_text(json.dumps(res, indent=2))
    _figure(test, thr, sim_test, sim_thr)
    print(json.dumps({k: res[k] for k in ("real", "twin")}, indent=1)[:6000])


def _figure(test, thr, sim, sim_thr) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    ax = axes[0]
    for motored, colour, label in ((False, "tab:blue", "fired"), (True, "tab:red", "motored")):
        x = np.concatenate([r["score"] for r in test if r["motored"] == motored])
        ax.hist(x, bins=40, range=(-0.02, 0.08), color=colour, alpha=0.7, label=label)
    ax.axvline(thr, color="k", ls="--", label="threshold (real training)")
    ax.set(title="real test records", xlabel="work proxy s (-)", ylabel="cycles", yscale="log")
    ax.legend(fontsize=8)
    ax = axes[1]
    ok = np.isfinite(sim["score"])
    bl, sc = sim["burn_limit"][ok], sim["score"][ok]
    for m, colour, label in (
        (bl == 1, "tab:blue", "fired"),
        ((bl > 0) & (bl < 1), "tab:orange", "partial misfire"),
        (bl == 0, "tab:red", "complete misfire"),
    ):
        ax.hist(sc[m], bins=40, range=(-0.01, 0.04), color=colour, alpha=0.7, label=label)
    ax.axvline(sim_thr, color="k", ls="--", label="threshold (twin training)")
    ax.axvline(thr, color="grey", ls=":", label="threshold (real training)")
    ax.set(title="genset-196 twin, test seeds", xlabel="work proxy s (-)", yscale="log")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)


if __name__ == "__main__":
    main()
