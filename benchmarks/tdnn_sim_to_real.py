"""Sim-to-real for the TDNN (issue 15): regimes (a), (b), (c) side by side on the real test cycles.

    python benchmarks/tdnn_sim_to_real.py     # -> benchmarks/results/tdnn_sim_to_real.json
    python benchmarks/tdnn_sim_to_real.py --twin twin.toml   # a twin of an earlier run

The genset recordings of `tue-4gb10`, imported and split as `benchmarks/tdnn_real.py` does: per
state (folder and load) the last repeat is the test record, the one before it validates, the
others train. The twin is identified from TRAINING records only: `jaxengine fit twin` on 20 fired
training records (round robin over the states) and up to 6 motored run-downs, starting from the
`genset-196` preset. Then, each with 1000 delays and up to 300 gradient steps:

- (a) real: `fit.fit_tdnn` on the training records, the validation records choosing;
- (b) twin: `fit.fit_tdnn` on `N_TWIN` twin records (`fit.tdnn.twin_data`: operating points
  spread around the twin's fitted records, cycle-to-cycle variation, the first training
  record's wheel with its pitch errors, 1 us edge jitter), validated on `N_TWIN_VAL` further
  twin records; no real pressure at all;
- (c) twin + real: (b)'s network fine-tuned on the real training records
  (`fit.tdnn.fine_tune.fine_tune_tdnn`: ridge towards the twin's FIR), the validation records
  choosing.

Scores per cycle on the test records (`estimators.cycle_scores`), beside B0 and B1 from the
real training records, on the same cycles.
"""

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import jax
import numpy as np


sys.path.insert(0, str(Path(__file__).resolve().parent))
from import_real import DATA, state_of  # noqa: E402
from real_split import measured_cycles, score_held_out, split_records  # noqa: E402

import jaxengine as je  # noqa: E402
from estimators.baselines import map_mean_cycle, mean_cycle  # noqa: E402
from estimators.tdnn.measured_input import measured_records, predict_measured  # noqa: E402
from fit import fit_tdnn  # noqa: E402
from fit.tdnn.fine_tune import fine_tune_tdnn  # noqa: E402
from fit.tdnn.twin_data import twin_points, twin_records, wheel_of_record  # noqa: E402
from jaxengine.recording import (  # noqa: E402
    engine_for_recording,
    import_recordings,
    records_dataset,
)


ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results" / "tdnn_sim_to_real.json"
N_DELAYS = 1000
STEPS = 300
N_TWIN_FIT = 20  # fired training records the twin is identified from
N_TWIN = 120  # twin records the network of (b) learns from (twice the real training records)
N_TWIN_VAL = 24  # further twin records that validate (b)
TWIN_CYCLES = 12  # per twin record: a real record's length (0.5 s at 3000 rpm)


def twin_inputs(train, motored):
    """The records the twin is identified from: N_TWIN_FIT fired training records, round robin
    over the states, and up to 6 run-downs."""
    by_state = defaultdict(list)
    for r in train:
        by_state[state_of(Path(r.info["file"]))].append(r)
    fired, k = [], 0
    while len(fired) < N_TWIN_FIT and any(k < len(v) for v in by_state.values()):
        fired += [v[k] for v in by_state.values() if k < len(v)]
        k += 1
    return fired[:N_TWIN_FIT] + motored[:6]


def twin_from_training(used, spec, folder):
    """`jaxengine fit twin` on the records `used`; returns (twin TOML path, wall s)."""
    data = os.path.join(folder, "twin_train.h5")
    je.io.save(data, records_dataset(used, spec))
    out = os.path.join(folder, "twin.toml")
    exe = os.path.join(os.path.dirname(sys.executable), "jaxengine")
    cmd = [exe, "fit", "twin", "--data", data, "--engine", "genset-196", "--out", out]
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"jaxengine fit twin failed:\n{proc.stderr[-3000:]}")
    print(proc.stdout[-1500:])
    return Path(out), time.perf_counter() - t


def twin_training(twin_path, used, wheel):
    """(learn, val) twin records of regime (b), and the facts of how they were made."""
    report = json.loads(twin_path.with_suffix(".json").read_text())
    speed = {r.info["file"]: float(np.nanmean(np.asarray(r.result.mean_speed_rpm))) for r in used}
    rows = [r for r in report["records"] if not r["motored"]]
    own = np.array([[r["own"][k] for k in ("intake_pressure_bar", "start_deg", "duration_deg",
                                           "m", "energy_j")] for r in rows])  # fmt: skip
    rpm = np.array([speed[r["name"]] for r in rows])
    spec = je.load_spec(str(twin_path))
    pts = twin_points(rpm, own, N_TWIN, seed=0)
    t = time.perf_counter()
    learn = [r[:2] for r in twin_records(spec, pts, n_cycles=TWIN_CYCLES, wheel=wheel, seed=0)]
    sim_s = time.perf_counter() - t
    pts_val = twin_points(rpm, own, N_TWIN_VAL, seed=1)
    val = [r[:2] for r in twin_records(spec, pts_val, n_cycles=TWIN_CYCLES, wheel=wheel, seed=1)]
    facts = {
        "twin_records": len(learn),
        "twin_val_records": len(val),
        "twin_cycles": TWIN_CYCLES,
        "simulate_s": sim_s,
        "identified": report["shared"],
        "twin_train_medians": report["medians"]["train"]["twin"],
        "speed_rpm_range": [float(pts.speed_rpm.min()), float(pts.speed_rpm.max())],
        "intake_pressure_bar_range": [float(pts.own[:, 0].min()), float(pts.own[:, 0].max())],
    }
    return learn, val, facts


def main() -> None:
    if not DATA.is_dir():
        raise SystemExit(f"the genset recordings are not at {DATA}")
    spec = engine_for_recording(
        cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5
    )
    t0 = time.perf_counter()
    done, _ = import_recordings(sorted(DATA.rglob("*.gz")), spec)
    import_s = time.perf_counter() - t0
    argv = sys.argv[1:]
    twin = Path(argv[argv.index("--twin") + 1]) if "--twin" in argv else None
    run(spec, done, import_s, twin)


def run(spec, done, import_s, twin=None) -> None:
    """The protocol on the imported records `done`; `twin`: a twin TOML an earlier run
    identified from the same training records (else `jaxengine fit twin` makes it)."""
    states = split_records(done, validation=True)
    train = [r for tr, _, _ in states.values() for r in tr]
    val = [r for _, va, _ in states.values() for r in va]
    test_files = {r.info["file"] for _, _, te in states.values() for r in te}
    motored = [r for r in done if r.info["motored"] and r.info["file"] not in test_files]
    grid = np.asarray(done[0].result.crank_angle_deg)
    vol = np.asarray(done[0].result.volume)[0]
    train_cycles = [measured_cycles(r) for r in train]
    train_points = [state_of(Path(r.info["file"])) for r in train]
    real = [seg[:2] for r in train for seg in measured_records(r.result)]
    real_val = [seg[:2] for r in val for seg in measured_records(r.result)]

    used = twin_inputs(train, motored)
    if twin is None:
        twin_path, identify_s = twin_from_training(used, spec, tempfile.mkdtemp())
    else:
        twin_path, identify_s = twin, json.loads(twin.with_suffix(".json").read_text())["wall_s"]
    assert not {r.info["file"] for r in used} & test_files
    wheel = wheel_of_record(train[0].result)
    t_learn, t_val, facts = twin_training(twin_path, used, wheel)

    models = {}
    t = time.perf_counter()
    m, info = fit_tdnn(real, N_DELAYS, val_records=real_val, steps=STEPS, key=jax.random.key(0))
    models["a_real"] = (m, info, time.perf_counter() - t)
    t = time.perf_counter()
    mb, info = fit_tdnn(t_learn, N_DELAYS, val_records=t_val, steps=STEPS, key=jax.random.key(0))
    models["b_twin"] = (mb, info, time.perf_counter() - t)
    t = time.perf_counter()
    m, info = fine_tune_tdnn(mb, real, val_records=real_val, steps=STEPS, key=jax.random.key(0))
    models["c_twin_then_real"] = (m, info, time.perf_counter() - t)

    tests = {state: test[0] for state, (_, _, test) in states.items()}
    predictions = {
        name: {state: predict_measured(model, r.result) for state, r in tests.items()}
        for name, (model, _, _) in models.items()
    }
    b1 = {state: map_mean_cycle(train_cycles, train_points, state)[0] for state in tests}
    rows, overall = score_held_out(tests, predictions, grid, vol, mean_cycle(train_cycles), b1)
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_average": os.getloadavg()[0],
        "regimes": {
            name: {
                "n_delays": N_DELAYS,
                "steps": STEPS,
                "kept": info.kept,
                "ridge": info.ridge,
                "val_r2": info.val_r2,
                "train_s": wall,
            }
            for name, (_, info, wall) in models.items()
        },
        "twin": {
            "fitted_on": [str(Path(r.info["file"]).relative_to(DATA)) for r in used],
            "identify_s": identify_s,
            **facts,
        },
        "import_s": import_s,
        "train_records": len(train),
        "val_records": len(val),
        "test_records": len(rows),
        "overall": overall,
        "states": rows,
    }
    OUT.write_text(json.dumps(res, indent=2))
    print(json.dumps({k: v for k, v in res.items() if k not in ("states", "twin")}, indent=1))


if __name__ == "__main__":
    main()
