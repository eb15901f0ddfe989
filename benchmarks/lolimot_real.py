"""The LOLIMOT MFB50 sensor on real cycles: trained on the genset's training records, scored on
the held-out last repeat of each fuel and load, beside B0 and B1 on the same cycles.

    python benchmarks/lolimot_real.py        # -> benchmarks/results/lolimot_real.json, .png

The 120 raw recordings of `tue-4gb10` are imported with the engine geometry only (as
`jaxengine import`); the split is `real_split.split_records` (per fuel and load, the last
repeat is the test record, the others train). The sensor is trained and run through the
command line exactly as a user would: `jaxengine train lolimot --data train.h5` (labels: R&W
MFB50 of the calibrated measured pressure; input: the flywheel speed alone, a single-cylinder
record having no intake pressure), `jaxengine predict lolimot --data test.h5`. Scores per cycle
over the test cycles the sensor estimated (valid, not flagged misfire): |MFB50 error| median,
RMSE and the cycle-resolved skill (correlation of predicted and measured deviations from each
record's mean MFB50). B0: the mean MFB50 of all training cycles; B1: the mean of the training
cycles of the same fuel and load (what a spark map gives). No test cycle enters training.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np


sys.path.insert(0, str(Path(__file__).resolve().parent))
from import_real import DATA  # noqa: E402
from real_split import split_records  # noqa: E402

import jaxengine as je  # noqa: E402
from estimators.cycle_scores import cycle_skill  # noqa: E402
from jaxengine.cli.lolimot_records import on_the_map  # noqa: E402
from jaxengine.cli.prediction_file import cycle_labels  # noqa: E402
from jaxengine.recording import engine_for_recording, import_recordings, records_dataset  # noqa: E402


ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results" / "lolimot_real.json"
FIGURE = ROOT / "benchmarks" / "results" / "lolimot_real.png"
GEOMETRY = dict(cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5)
EXE = str(Path(sys.executable).with_name("jaxengine"))


def _cli(*args) -> tuple[str, float]:
    t0 = time.perf_counter()
    proc = subprocess.run([EXE, *map(str, args)], capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"jaxengine {' '.join(map(str, args))} failed:\n{proc.stderr[-3000:]}")
    return proc.stdout + proc.stderr, time.perf_counter() - t0


def training_labels(records) -> np.ndarray:
    """The R&W MFB50 (deg) of the valid fired cycles of `records` (NaN-free)."""
    out = []
    for r in records:
        res = r.result
        p = np.asarray(res.pressure, np.float64)[:, 0]
        lab = cycle_labels(p, np.asarray(res.crank_angle_deg), np.asarray(res.volume)[0])
        m = lab["mfb50"][np.asarray(res.cycle_valid, bool)]
        out.append(m[np.isfinite(m)])
    return np.concatenate(out) if out else np.zeros(0)


def scores(err, true, pred, record) -> dict:
    """Median |error|, RMSE (deg) and skill of per-cycle MFB50 estimates."""
    return {
        "n_cycles": int(err.size),
        "median_abs_deg": float(np.median(np.abs(err))),
        "rmse_deg": float(np.sqrt(np.mean(err**2))),
        "p95_abs_deg": float(np.percentile(np.abs(err), 95)),
        "skill_mfb50": float(cycle_skill(true, pred, record)),
    }


def main() -> None:
    if not DATA.is_dir():
        raise SystemExit(f"the genset recordings are not at {DATA}")
    spec = engine_for_recording(**GEOMETRY)
    t0 = time.perf_counter()
    done, _ = import_recordings(sorted(DATA.rglob("*.gz")), spec)
    import_s = time.perf_counter() - t0
    states = split_records(done, validation=False)
    train = [r for tr, _ in states.values() for r in tr]
    tests = [te[0] for _, te in states.values()]
    names = list(states)
    folder = Path(tempfile.mkdtemp())
    je.io.save(folder / "train.h5", records_dataset(train, spec))
    je.io.save(folder / "test.h5", records_dataset(tests, spec))
    model = folder / "mfb50.eqx"
    train_log, train_s = _cli("train", "lolimot", "--data", folder / "train.h5", "--out", model)
    pred_path = folder / "pred.h5"
    predict_log, predict_s = _cli(
        "predict", "lolimot", "--model", model, "--data", folder / "test.h5", "--out", pred_path
    )
    with h5py.File(pred_path) as f:
        true, pred = f["mfb50_true"][...], f["mfb50_pred"][...]
        valid, record = f["cycle_valid"][...].astype(bool), f["record"][...]
        misfire = f["misfire_filtered"][...].astype(bool) if "misfire_filtered" in f else None
    b0 = float(np.mean(training_labels(train)))
    b1 = {s: float(np.mean(training_labels(states[s][0]))) for s in names}
    labelled = valid & np.isfinite(true)
    est = labelled & np.isfinite(pred)
    b1_cycle = np.array([b1[names[i]] for i in record])
    # On the map: B1 plus the sensor's per-cycle deviation from its own mean over the record's
    # estimated cycles (no measured test pressure enters), as the observer's --reference map.
    on_map = np.full(pred.shape, np.nan)
    for i, s in enumerate(names):
        k = est & (record == i)
        on_map[k] = on_the_map(pred[k], record[k], b1[s])
    rows = {}
    for i, s in enumerate(names):
        k = est & (record == i)
        if not k.any():
            rows[s] = {"cycles": 0, "labelled": int((labelled & (record == i)).sum())}
            continue
        rows[s] = {
            "test_file": str(Path(tests[i].info["file"]).relative_to(DATA)),
            "train_records": len(states[s][0]),
            "labelled": int((labelled & (record == i)).sum()),
            "cycles": int(k.sum()),
            "lolimot": scores(pred[k] - true[k], true[k], pred[k], record[k]),
            "lolimot_on_map": scores(on_map[k] - true[k], true[k], on_map[k], record[k]),
            "B0": scores(b0 - true[k], true[k], np.full(k.sum(), b0), record[k]),
            "B1": scores(b1[s] - true[k], true[k], np.full(k.sum(), b1[s]), record[k]),
        }
    overall = {
        "lolimot": scores(pred[est] - true[est], true[est], pred[est], record[est]),
        "lolimot_on_map": scores(on_map[est] - true[est], true[est], on_map[est], record[est]),
        "B0": scores(b0 - true[est], true[est], np.full(est.sum(), b0), record[est]),
        "B1": scores(b1_cycle[est] - true[est], true[est], b1_cycle[est], record[est]),
    }
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_average": os.getloadavg()[0],
        "command": "jaxengine train lolimot --data train.h5 (defaults); jaxengine predict "
        "lolimot --data test.h5",
        "import_s": import_s,
        "train_s": train_s,
        "predict_s": predict_s,
        "train_records": len(train),
        "test_records": len(tests),
        "test_cycles_labelled": int(labelled.sum()),
        "test_cycles_estimated": int(est.sum()),
        "flagged_misfire": None if misfire is None else int((misfire & labelled).sum()),
        "train_report": [line for line in train_log.splitlines() if "B1" in line or "warn" in line],
        "overall": overall,
        "states": rows,
        "regime": "(a) real records only",
    }
    OUT.write_text(json.dumps(res, indent=2))
    print(train_log[-2000:])
    print(json.dumps({k: v for k, v in res.items() if k != "states"}, indent=1))
    _figure(names, true, pred, est, record, b1)


def _figure(names, true, pred, est, record, b1) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    ax = axes[0]
    for i, s in enumerate(names):
        k = est & (record == i)
        if k.any():
            ax.plot(true[k], pred[k], ".", ms=4, label=s)
    lim = [np.nanmin(true[est]) - 1, np.nanmax(true[est]) + 1]
    ax.plot(lim, lim, "k-", lw=0.8)
    ax.set(xlabel="measured MFB50 (deg, R&W)", ylabel="LOLIMOT MFB50 (deg)",
           title="held-out records, per cycle")  # fmt: skip
    ax.legend(fontsize=6, ncol=2)
    ax = axes[1]
    med = lambda e: np.median(np.abs(e)) if e.size else np.nan
    x = np.arange(len(names))
    m_l = [med((pred - true)[est & (record == i)]) for i in x]
    m_b = [med((b1[s] - true)[est & (record == i)]) for i, s in enumerate(names)]
    ax.bar(x - 0.2, m_l, 0.4, label="LOLIMOT")
    ax.bar(x + 0.2, m_b, 0.4, label="B1 (mean of the same state's training cycles)")
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
    ax.set(ylabel="|MFB50 error| median (deg)", title="per held-out record")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)


if __name__ == "__main__":
    main()
