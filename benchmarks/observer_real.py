"""The sliding-mode observer on real cycles, against the mean cycle (B0) and the map (B1), on the
same cycles.

    python benchmarks/observer_real.py [--engine twin.toml] [--preset]
    # benchmarks/results/observer_real.json was written with --preset
    # -> benchmarks/results/observer_real.json, observer_real.png

The genset recordings of `tue-4gb10` are imported as `jaxengine import` does (engine geometry
only). A state is a folder and load (e.g. E5 half); per state the last repeat is the test record
and the others train (states with fewer than three imported repeats and motored records are left
out, the test states of benchmarks/tdnn_real.py). The observer reads the test record's wheel
edges only. Its combustion law comes from a map of Wiebe laws identified on the training
records' calibrated pressure (`fit.wiebe.record_map.record_wiebe_map`, one map per folder over
the loads' intake pressure), read at the test record's operating point: its own mean crank
speed and the intake pressure that its load's training records imply
(`record_intake_pressure`). Its crank model is a twin identified by `jaxengine fit twin` on
training records only (two per state and the motored run-downs; written to
benchmarks/results/observer_real_twin.toml, reused when present); `--preset` adds the unfitted
`genset-196` preset for comparison. Nothing of a test record but its wheel edges enters the
observer; its pressure is only scored.

Scores are per cycle (`estimators.cycle_scores`): R^2 of the trace, peak pressure, its angle,
IMEP and MFB50 (Rassweiler-Withrow of the calibrated measured pressure), and the cycle-resolved
skill, beside B0 and B1 on the same cycles. "On the map" variants add the observer's per-cycle
deviation from its own mean over the test record to B1: what the observer knows of *this* cycle,
on the map's level (no measured pressure of the test record enters).
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np


sys.path.insert(0, str(Path(__file__).resolve().parent))
from import_real import DATA  # noqa: E402
from real_split import measured_cycles, score_held_out, split_records  # noqa: E402

import jaxengine as je  # noqa: E402
from estimators.baselines import mean_cycle  # noqa: E402
from estimators.observer.records import (  # noqa: E402
    deviation_gain,
    observe_records,
    on_the_map,
    record_intake_pressure,
)  # noqa: E402
from fit.wiebe.record_map import record_wiebe_map  # noqa: E402
from jaxengine.recording import engine_for_recording, import_recordings  # noqa: E402


ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results" / "observer_real.json"
FIGURE = ROOT / "benchmarks" / "results" / "observer_real.png"
TWIN = ROOT / "benchmarks" / "results" / "observer_real_twin.toml"
GEOMETRY = dict(cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5)


def fit_twin(states, done) -> float:
    """`jaxengine import` + `jaxengine fit twin` on training records (the first two repeats of
    each state and the motored run-downs) into TWIN; the wall time (s)."""
    files = [r.info["file"] for train, _ in states.values() for r in train[:2]]
    files += [r.info["file"] for r in done if r.info["motored"]]
    exe = str(Path(sys.executable).parent / "jaxengine")
    flags = ["--cylinders", "1", "--bore-mm", "67", "--stroke-mm", "55", "--conrod-mm", "84"]
    flags += ["--compression-ratio", "8.5"]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        rec = os.path.join(tmp, "train.h5")
        subprocess.run([exe, "import", *files, "--out", rec, "--skip-broken", *flags], check=True)
        out = os.path.join(tmp, "twin.toml")
        cmd = [exe, "fit", "twin", "--data", rec, "--engine", "genset-196", "--out", out]
        subprocess.run(cmd, check=True)
        TWIN.write_text(Path(out).read_text())
    return time.perf_counter() - t0


def laws(spec, states):
    """Per state: the map's law at the test record's point and the intake pressure (bar); the
    maps' build time (s). One map per folder, over its loads' intake pressure."""
    by_folder = defaultdict(list)
    for state in states:
        by_folder[state.rsplit(" ", 1)[0]].append(state)
    out, t0 = {}, time.perf_counter()
    for folder, names in by_folder.items():
        pin = {s: record_intake_pressure([r.result for r in states[s][0]], spec) for s in names}
        names = sorted(names, key=lambda s: pin[s])
        grid = np.array([pin[s] for s in names])
        grid += 1e-6 * np.arange(grid.size)  # strictly increasing
        speed = np.mean(
            [float(np.nanmean(r.result.mean_speed_rpm)) for s in names for r in states[s][0]]
        )
        groups = [[r.result for r in states[s][0]] for s in names]
        law_map = record_wiebe_map(spec, groups, [speed], grid, chunk=64)
        for s, p in zip(names, grid):
            test = states[s][1][0].result
            out[s] = (law_map.at(float(np.nanmean(test.mean_speed_rpm)), p), float(p), law_map)
    return out, time.perf_counter() - t0


def training_gain(spec, states, law):
    """The observer's deviation gain (`deviation_gain`) on the training records, each observed
    offline with the map's law at its own speed; (gain, wall s)."""
    recs, laws_, pins = [], [], []
    for s, (train, _) in states.items():
        law_map, p = law[s][2], law[s][1]
        for r in train:
            recs.append(r.result)
            laws_.append(law_map.at(float(np.nanmean(r.result.mean_speed_rpm)), p))
            pins.append(p)
    stack = lambda f: np.stack([np.asarray(getattr(w, f)) for w in laws_])
    wiebe = je.Wiebe(start_deg=stack("start_deg"), duration_deg=stack("duration_deg"),
                     m=stack("m"), energy_j=stack("energy_j"))  # fmt: skip
    t0 = time.perf_counter()
    obs = observe_records(spec, recs, wiebe=wiebe, intake_pressure_bar=np.array(pins))
    meas = [np.asarray(r.pressure, np.float64)[:, 0] for r in recs]
    gain = deviation_gain(obs, meas, [np.asarray(r.cycle_valid, bool) for r in recs])
    return gain, time.perf_counter() - t0


def observe(spec, states, law):
    """{variant: {state: pressure [C, S]}} of the observer on the test records, and the walls."""
    names = list(states)
    tests = [states[s][1][0].result for s in names]
    stack = lambda f: np.stack([np.asarray(getattr(law[s][0], f)) for s in names])
    wiebe = je.Wiebe(
        start_deg=stack("start_deg"),
        duration_deg=stack("duration_deg"),
        m=stack("m"),
        energy_j=stack("energy_j"),
    )
    pin = np.array([law[s][1] for s in names])
    out, walls = {}, {}
    for name, offline in (("offline", True), ("online", False)):
        t0 = time.perf_counter()
        p = observe_records(spec, tests, wiebe=wiebe, intake_pressure_bar=pin, offline=offline)
        walls[name] = time.perf_counter() - t0
        out[name] = dict(zip(names, p))
    return out, walls


def main(engine: str | None, preset: bool) -> None:
    if not DATA.is_dir():
        raise SystemExit(f"the genset recordings are not at {DATA}")
    done, _ = import_recordings(sorted(DATA.rglob("*.gz")), engine_for_recording(**GEOMETRY))
    states = split_records(done, validation=False)
    twin_s = None
    if engine is None and not TWIN.exists():
        twin_s = fit_twin(states, done)
    twin = je.load_spec(engine or str(TWIN))
    specs = {"observer": twin}
    if preset:
        specs["observer_preset"] = je.presets.get("genset-196")
    grid = np.asarray(done[0].result.crank_angle_deg)
    vol = np.asarray(done[0].result.volume)[0]
    train = [r for tr, _ in states.values() for r in tr]
    train_cycles = [measured_cycles(r) for r in train]
    preds, walls, map_s = {}, {}, {}
    law_of = {}
    for name, spec in specs.items():
        law_of[name], map_s[name] = laws(spec, states)
        p, w = observe(spec, states, law_of[name])
        preds[name], walls[name] = p["offline"], w["offline"]
        preds[f"{name}_online"], walls[f"{name}_online"] = p["online"], w["online"]
    gain, gain_s = training_gain(twin, states, law_of["observer"])
    tests = {state: test[0] for state, (_, test) in states.items()}
    b1 = {state: mean_cycle([measured_cycles(x) for x in tr]) for state, (tr, _) in states.items()}

    def on_map(state, keep, kept, b1_state):
        # B1 plus the observer's deviation from its own mean over this record's cycles (no
        # measured pressure enters), as `jaxengine observe --reference map` writes it.
        ok = np.ones(int(keep.sum()), bool)
        out = {
            f"{n}_on_map": on_the_map(kept[n], ok, b1_state)
            for n in ("observer", "observer_online")
            if n in kept
        }
        # the deviation scaled by the gain learnt on the training records
        out["observer_on_map_gain"] = on_the_map(kept["observer"], ok, b1_state, gain)
        return out

    rows, overall = score_held_out(
        tests,
        preds,
        grid,
        vol,
        mean_cycle(train_cycles),
        b1,
        derive=on_map,
        row_info=lambda state: {"train_records": len(states[state][0])},
    )
    true_cycles = sum(row["cycles"] for row in rows.values())
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_average": os.getloadavg()[0],
        "crank_model": {
            "observer": f"twin ({os.path.relpath(engine or TWIN, ROOT)}), fitted on training "
            "records only",
            **({"observer_preset": "genset-196 preset, no fit"} if preset else {}),
        },
        "twin_fit_s": twin_s,
        "inertia_kg_m2": {
            n: float(np.sum(np.asarray(s.crank.inertia)) + float(s.dynamometer.inertia))
            for n, s in {**specs, "genset-196": je.presets.get("genset-196")}.items()
        },
        "law": "fit.wiebe.record_map per folder over the loads' intake pressure, training records",
        "map_build_s": map_s,
        "observe_s": walls,
        "deviation_gain": {
            "gain": gain,
            "from": "the training records, observed offline",
            "wall_s": gain_s,
        },  # fmt: skip
        "train_records": len(train),
        "test_records": len(rows),
        "test_cycles": true_cycles,
        "overall": overall,
        "states": rows,
    }
    OUT.write_text(json.dumps(res, indent=2))
    print(json.dumps({k: v for k, v in res.items() if k != "states"}, indent=1))
    _figure(states, preds["observer"], grid)


def _figure(states, predicted, grid) -> None:
    """Measured, observer and B1 mean cycles of one test record; per-cycle peak pressure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    state = "E5 full" if "E5 full" in states else next(iter(states))
    train, (r,) = states[state]
    t = np.asarray(r.result.pressure)[:, 0]
    p = predicted[state]
    ok = np.asarray(r.result.cycle_valid) & np.isfinite(p).all(1) & np.isfinite(t).all(1)
    b1 = mean_cycle([measured_cycles(x) for x in train])
    near = (grid >= -60) & (grid <= 100)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    ax = axes[0]
    ax.plot(grid[near], t[ok].mean(0)[near] / 1e5, "k-", lw=1.6, label="measured, mean cycle")
    ax.plot(grid[near], p[ok].mean(0)[near] / 1e5, "C0--", lw=1.4, label="observer, mean cycle")
    ax.plot(grid[near], b1[near] / 1e5, "C3:", lw=1.6, label="B1: training records' mean")
    ax.set(
        title=f"{state} (test record {Path(r.info['file']).name}): mean over {int(ok.sum())} "
        "cycles",
        xlabel="crank angle (deg after firing TDC)",
        ylabel="pressure (bar)",
    )
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)
    ax = axes[1]
    k = np.flatnonzero(ok)
    ax.plot(k, t[ok].max(1) / 1e5, "ko-", label="measured")
    ax.plot(k, p[ok].max(1) / 1e5, "C0s--", label="observer")
    ax.axhline(b1.max() / 1e5, color="C3", ls=":", label="B1")
    ax.set(title="peak pressure per cycle", xlabel="cycle of the test record", ylabel="bar")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--engine", help="the observer's crank model (TOML); default: fit a twin")
    ap.add_argument("--preset", action="store_true", help="also the unfitted genset-196 preset")
    a = ap.parse_args()
    main(a.engine, a.preset)
