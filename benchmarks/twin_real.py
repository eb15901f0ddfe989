"""Twin targets on the genset recordings (issue 14): a calibrated twin from 20 real records,
scored on whole records held out, against the nominal preset with no fit.

Data: the single-cylinder genset of `../shared/real-data/tue-4gb10/` (README.md there), imported
by `jaxengine import` with the course's geometry (67 x 55 mm, conrod 84 mm, CR 8.5), or the
record datasets given with `--data`. The fired records (full, half and no electrical load: the
load is in the file names, the operating data the twin's held-out records are driven by) and the
motored run-downs; every 4th fired record is held out, the first 20 others are fitted.
`fit.identify_engine` starts from the `genset-196` preset; the baseline is that preset with no
fit (its own combustion correlations at the measured speed). Scores per held-out record: RMS of
the mean-cycle pressure error (% of the measured peak), peak-angle error (deg), IMEP error (%),
RMS error of the speed ripple (% of the measured ripple), and the IMEP error in bar beside the
relative one. `--tdc-shift per-folder` makes the import's TDC a twin unknown per folder
(`fit.twin.tdc`; default none). float64. Writes
benchmarks/results/twin_real.json (twin_real_quick.json with --quick) and
benchmarks/results/twin_real.png.

    python benchmarks/twin_real.py [--quick] [--data rec.h5 ...] [--tdc-shift none]
    python benchmarks/twin_real.py --simulated     # the same protocol on simulated records

`--simulated` runs the protocol on 26 records simulated from a known engine (the preset with
inertia x1.6, CR 9.2, conrod 90 mm, Woschni x1.3; cycle-to-cycle variation on, 4 cycles each,
intake pressure 0.45-0.95 bar as the load), so the recovered values have a known answer, and
writes benchmarks/results/twin_real_simulated.json.
"""

import glob
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time

import jax


jax.config.update("jax_enable_x64", True)
import numpy as np

import fit
import jaxengine as je
from fit.twin import EXTRA_SCORES, SCORE_NAMES, TARGETS


QUICK = "--quick" in sys.argv
SIMULATED = "--simulated" in sys.argv
NAME = "twin_real_simulated" if SIMULATED else "twin_real_quick" if QUICK else "twin_real"
RESULT = f"benchmarks/results/{NAME}.json"
FIGURE = f"benchmarks/results/{NAME}.png"
DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "real-data")
FOLDER = os.path.join(DATA, "tue-4gb10")
N_TRAIN = 6 if QUICK else 20
GEOMETRY = ["--cylinders", "1", "--bore-mm", "67", "--stroke-mm", "55", "--conrod-mm", "84"]
GEOMETRY += ["--compression-ratio", "8.5"]


def _option(flag, default):
    """The value after `flag` on the command line, else `default`."""
    argv = sys.argv[1:]
    return next((argv[i + 1] for i, a in enumerate(argv[:-1]) if a == flag), default)


TDC_SHIFT = _option("--tdc-shift", "none")  # fit.identify_engine(tdc_shift=...)
RIPPLE_WEIGHT = float(_option("--ripple-weight", "0.1"))  # fit.twin.SimSettings.ripple_weight


def load_of(name):
    """The electrical load of a record from its file name (1 full, 0.5 half, 0 none; None for a
    run-down): the operating data a user knows of a genset run."""
    low = os.path.basename(name).lower()
    if re.search(r"full", low):
        return 1.0
    if re.search(r"half", low):
        return 0.5
    if re.search(r"(^|[-_])(no|n0)[-_]", low):
        return 0.0
    return None


def imported(paths):
    """The record datasets: --data files, else the shared recordings through `jaxengine import`."""
    if paths:
        return [je.io.load(p) for p in paths], 0.0
    files = sorted(glob.glob(os.path.join(FOLDER, "*", "*.gz")))
    if not files:
        sys.exit(f"no recordings under {FOLDER}; pass --data rec.h5")
    out = os.path.join(tempfile.mkdtemp(), "rec.h5")
    t = time.perf_counter()
    exe = os.path.join(os.path.dirname(sys.executable), "jaxengine")
    cmd = [exe, "import", *files, "--out", out, "--skip-broken", *GEOMETRY]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if not os.path.exists(out):
        sys.exit(f"jaxengine import wrote nothing:\n{proc.stderr[-2000:]}")
    return [je.io.load(out)], time.perf_counter() - t


def subset(ds, keep):
    """The dataset with only the entries whose file names are in `keep` (None if none)."""
    names = [str(r.get("file", "")) for r in ds.meta.get("records", [])]
    idx = np.array([k for k, n in enumerate(names) if n in keep], int)
    if idx.size == 0:
        return None
    take = lambda a: np.asarray(a)[idx] if np.ndim(a) and np.shape(a)[0] == len(names) else a
    meta = dict(ds.meta, records=[ds.meta["records"][k] for k in idx])
    return je.io.Dataset(
        ops=jax.tree.map(take, ds.ops),
        result=jax.tree.map(take, ds.result),
        sensors={},
        spec=ds.spec,
        meta=meta,
    )


TRUE = np.array([1.6, 9.2, 0.090, 1.3])  # the simulated engine: fit.twin.SHARED


def simulated():
    """26 fired records of a known engine: 20 fitted, 6 held out (every 4th and the last)."""
    import jax.numpy as jnp

    spec = je.presets.get("genset-196")
    true = fit.twin.apply_shared(spec, jnp.asarray(TRUE))
    n = 26
    rng = np.random.default_rng(0)
    load = np.linspace(0.0, 1.0, n)
    ops = je.OperatingPoint(
        speed_rpm=jnp.asarray(3050.0 - 120.0 * load + rng.normal(0, 10, n)),
        intake_pressure_bar=jnp.asarray(0.45 + 0.5 * load),
        spark_advance_deg=jnp.asarray(np.full(n, 24.0)),
    )
    keys = jax.random.split(jax.random.key(0), n)
    sim = lambda o, k: je.simulate(true, o, n_cycles=4, key=k, step_deg=1.0, output_step_deg=1.0)
    t = time.perf_counter()
    res = jax.vmap(sim)(ops, keys)
    sim_s = time.perf_counter() - t
    meta = {"records": [{"file": f"sim-{i:02d}", "motored": False} for i in range(n)]}
    ds = je.io.Dataset(ops=ops, result=res, sensors={}, spec=true, meta=meta)
    hold = [f"sim-{i:02d}" for i in range(3, n, 4)]
    t = time.perf_counter()
    tw = fit.identify_engine(ds, spec, holdout=hold, operating=load, max_steps=15)
    wall = time.perf_counter() - t
    print(tw.summary())
    results = {
        "device": str(jax.devices()[0]),
        "jax": jax.__version__,
        "platform": platform.platform(),
        "load_average": os.getloadavg()[0],
        "n_fitted": n - len(hold),
        "held_out": hold,
        "simulate_s": sim_s,
        "identify_s": wall,
        "true": dict(zip(fit.twin.SHARED, TRUE.tolist())),
        "identified": tw.shared,
        "identified_std": tw.shared_std,
        "relative_error": {
            k: abs(tw.shared[k] / v - 1.0) for k, v in zip(fit.twin.SHARED, TRUE.tolist())
        },
        "message": tw.message,
        "iterations": tw.iterations,
        "holdout_median": tw.medians("holdout"),
        "holdout_baseline_median": tw.medians("holdout", baseline=True),
        "train_median": tw.medians("train"),
        "targets": TARGETS,
    }
    with open(RESULT, "w") as fh:
        json.dump(results, fh, indent=1, default=float)
    print(f"identify {wall:.0f} s; wrote {RESULT}")
    figure(tw, tw.holdout[0])


def main():
    if SIMULATED:
        return simulated()
    argv = sys.argv[1:]
    paths = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--data"]
    datasets, import_s = imported(paths)
    tg = fit.twin.record_targets(datasets)
    loads = [load_of(n) for n in tg.names]
    fired = [i for i in range(len(tg.names)) if not tg.motored[i] and loads[i] is not None]
    runs = [i for i in range(len(tg.names)) if tg.motored[i]][: 2 if QUICK else 6]
    hold = fired[3::4][: 2 if QUICK else 8]
    train = [i for i in fired if i not in hold][:N_TRAIN]
    keep = {tg.names[i] for i in train + hold + runs}
    chosen = [d for d in (subset(ds, keep) for ds in datasets) if d is not None]
    sel = fit.twin.record_targets(chosen)
    held = [n for n in sel.names if n in {tg.names[i] for i in hold}]
    # operating data: the electrical load (-1 for the run-downs, which match run-downs only)
    operating = np.array([load_of(n) if load_of(n) is not None else -1.0 for n in sel.names])
    spec = je.presets.get("genset-196")
    t = time.perf_counter()
    tw = fit.identify_engine(
        chosen,
        spec,
        holdout=held,
        operating=operating,
        max_steps=6 if QUICK else 15,
        tdc_shift=TDC_SHIFT,
        settings=fit.twin.SimSettings(ripple_weight=RIPPLE_WEIGHT),
    )
    wall = time.perf_counter() - t
    scored = list(tw.holdout)
    fitted = [i for i in range(len(tw.names)) if i not in tw.holdout]
    names = SCORE_NAMES + EXTRA_SCORES
    per = lambda s, idx=scored: {k: [float(s[k][i]) for i in idx] for k in names}
    results = {
        "device": str(jax.devices()[0]),
        "jax": jax.__version__,
        "platform": platform.platform(),
        "load_average": os.getloadavg()[0],
        "n_records_imported": len(tg.names),
        "n_fitted_fired": len(train),
        "n_fitted_rundowns": len(runs),
        "held_out": [os.path.basename(n) for n in held],
        "import_s": import_s,
        "identify_s": wall,
        "tdc_shift": TDC_SHIFT,
        "ripple_weight": RIPPLE_WEIGHT,
        "identified": tw.shared,
        "identified_std": tw.shared_std,
        "at_bounds": list(tw.at_bounds),
        "message": tw.message,
        "iterations": tw.iterations,
        "cost_history": list(tw.cost_history),
        "holdout_scores": per(tw.scores),
        "holdout_baseline": per(tw.baseline_scores),
        "train_records": [os.path.basename(tw.names[i]) for i in fitted],
        "train_scores": per(tw.scores, fitted),
        "train_baseline": per(tw.baseline_scores, fitted),
        "records": [dict(r, name=os.path.basename(r["name"])) for r in tw.to_dict()["records"]],
        "holdout_median": tw.medians("holdout"),
        "holdout_baseline_median": tw.medians("holdout", baseline=True),
        "train_median": tw.medians("train"),
        "train_baseline_median": tw.medians("train", baseline=True),
        "targets": TARGETS,
        "load_torque_nm": {
            os.path.basename(n): float(tw.load_torque[k]) for k, n in enumerate(sel.names)
        },
    }
    with open(RESULT, "w") as fh:
        json.dump(results, fh, indent=1, default=float)
    print(tw.summary())
    print(f"identify {wall:.0f} s; wrote {RESULT}")
    figure(tw, scored[0] if scored else 0)


def figure(tw, i):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = tw.traces
    th = tr["theta"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6))
    for key, style in (("measured", "k-"), ("twin", "C0-"), ("baseline", "C3--")):
        ax[0].plot(th, tr[f"{key}_pressure"][i] / 1e5, style, lw=1, label=key)
        ax[1].plot(th, tr[f"{key}_ripple"][i], style, lw=1, label=key)
    ax[0].set_xlim(-180, 180)
    ax[0].set_ylabel("pressure (bar)")
    ax[1].set_ylabel("speed ripple (rad/s)")
    for a in ax:
        a.set_xlabel("deg after firing TDC")
        a.legend(fontsize=8)
    fig.suptitle(f"held out: {os.path.basename(tw.names[i])}", fontsize=9)
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
