"""The TDNN on real cycles, against the mean cycle (B0) and the map (B1), on the same cycles.

    python benchmarks/tdnn_real.py        # -> benchmarks/results/tdnn_real.json, tdnn_real.png

The genset recordings of `tue-4gb10` are imported as `jaxengine import` does (engine geometry
only). A state is a folder and load (e.g. E5 half); per state the last repeat is the test record,
the one before it validates (the least-squares ridge and when to stop training), the others
train. Motored records and states with fewer than three imported repeats are left out. Nothing
of a test record is used in training, calibration or model choice; its TDC and gain come from
its own import.

Regime (a) of the sim-to-real protocol: the network learns from real records only. Scores are
per cycle (`estimators.cycle_scores`): R^2 of the trace, peak pressure, its angle, IMEP and MFB50
(Rassweiler-Withrow on the calibrated measured pressure), and the cycle-resolved skill.
"""

import json
import os
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np


sys.path.insert(0, str(Path(__file__).resolve().parent))
from import_real import DATA, state_of  # noqa: E402
from real_split import measured_cycles, score_held_out, split_records  # noqa: E402

from estimators.baselines import map_mean_cycle, mean_cycle  # noqa: E402
from estimators.tdnn.measured_input import measured_records, predict_measured  # noqa: E402
from fit import fit_tdnn  # noqa: E402
from jaxengine.recording import engine_for_recording, import_recordings  # noqa: E402


ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results" / "tdnn_real.json"
FIGURE = ROOT / "benchmarks" / "results" / "tdnn_real.png"
N_DELAYS = 1000
STEPS = 300


def main() -> None:
    if not DATA.is_dir():
        raise SystemExit(f"the genset recordings are not at {DATA}")
    spec = engine_for_recording(
        cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5
    )
    done, _ = import_recordings(sorted(DATA.rglob("*.gz")), spec)
    states = split_records(done, validation=True)
    train = [r for tr, _, _ in states.values() for r in tr]
    val = [r for _, va, _ in states.values() for r in va]
    grid = np.asarray(done[0].result.crank_angle_deg)
    vol = np.asarray(done[0].result.volume)[0]
    train_cycles = [measured_cycles(r) for r in train]
    train_points = [state_of(Path(r.info["file"])) for r in train]

    def ref(r):
        return map_mean_cycle(train_cycles, train_points, state_of(Path(r.info["file"])))[0]

    variants = {}
    for name, use_map in (("tdnn", False), ("tdnn_on_map", True)):
        recs = [
            seg[:2]
            for r in train
            for seg in measured_records(r.result, reference=ref(r) if use_map else None)
        ]
        vals = [
            seg[:2]
            for r in val
            for seg in measured_records(r.result, reference=ref(r) if use_map else None)
        ]
        t0 = time.perf_counter()
        model, info = fit_tdnn(recs, N_DELAYS, val_records=vals, steps=STEPS, key=jax.random.key(0))
        variants[name] = (model, info, use_map, time.perf_counter() - t0)
    tests = {state: test[0] for state, (_, _, test) in states.items()}
    predictions = {
        name: {
            state: predict_measured(model, r.result, reference=ref(r) if use_map else None)
            for state, r in tests.items()
        }
        for name, (model, _, use_map, _) in variants.items()
    }
    b1 = {state: ref(r) for state, r in tests.items()}
    rows, overall = score_held_out(tests, predictions, grid, vol, mean_cycle(train_cycles), b1)
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "regime": "(a) real records only",
        "variants": {
            name: {
                "what": "B1's mean cycle + the TDNN's deviation from it"
                if use_map
                else "the TDNN's pressure",
                "n_delays": N_DELAYS,
                "steps": STEPS,
                "kept": info.kept,
                "ridge": info.ridge,
                "val_r2": info.val_r2,
                "train_s": wall,
            }
            for name, (_, info, use_map, wall) in variants.items()
        },
        "train_records": len(train),
        "val_records": len(val),
        "test_records": len(rows),
        "overall": overall,
        "states": rows,
    }
    OUT.write_text(json.dumps(res, indent=2))
    print(json.dumps({k: v for k, v in res.items() if k != "states"}, indent=1))
    _figure(states, predictions["tdnn_on_map"], ref, grid)


def _figure(states, predicted, ref, grid) -> None:
    """`predicted`: the TDNN on the map's pressure of each state's test record."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxengine import analysis

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    near = (grid >= -60) & (grid <= 100)
    state = "E5 full" if "E5 full" in states else next(iter(states))
    r = states[state][2][0]
    p_true = np.asarray(r.result.pressure)[:, 0]
    p_pred = predicted[state]
    keep = np.flatnonzero(np.asarray(r.result.cycle_valid) & np.isfinite(p_pred).all(1))
    ax = axes[0]
    for j, c in enumerate(keep[:3]):
        ax.plot(grid[near], p_true[c, near] / 1e5, color=f"C{j}", lw=1.2)
        ax.plot(grid[near], p_pred[c, near] / 1e5, color=f"C{j}", lw=1, ls="--")
    ax.plot(grid[near], ref(r)[near] / 1e5, color="k", lw=1.5, ls=":", label="B1: the map's mean")
    ax.set(
        title=f"{state} (test record): measured (solid), TDNN on the map (dashed)",
        xlabel="crank angle (deg after firing TDC)",
        ylabel="pressure (bar)",
    )
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)
    colours = plt.get_cmap("tab20")
    for k, (what, unit) in enumerate((("peak pressure", "bar"), ("IMEP", "bar"))):
        ax = axes[1 + k]
        for n, (st, (_, _, test)) in enumerate(states.items()):
            r = test[0]
            vol = np.asarray(r.result.volume)[0]
            t = np.asarray(r.result.pressure)[:, 0]
            p = predicted[st]
            ok = np.asarray(r.result.cycle_valid) & np.isfinite(p).all(1)
            if ok.sum() < 2:
                continue
            if k == 0:
                yt, yp = t[ok].max(1), p[ok].max(1)
            else:
                yt = np.asarray(analysis.imep(t[ok], vol))
                yp = np.asarray(analysis.imep(p[ok], vol))
            ax.plot((yt - yt.mean()) / 1e5, (yp - yp.mean()) / 1e5, ".", color=colours(n), label=st)
        lim = np.array(ax.get_xlim())
        ax.plot(lim, lim, "k-", lw=0.5)
        ax.axhline(0.0, color="k", lw=1.5, ls=":")
        ax.set(
            title=f"{what} per test cycle, deviation from its record's mean",
            xlabel=f"measured ({unit})",
            ylabel=f"TDNN on the map ({unit}); B1 is the dotted 0",
        )
        ax.title.set_fontsize(9)
    axes[2].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)


if __name__ == "__main__":
    main()
