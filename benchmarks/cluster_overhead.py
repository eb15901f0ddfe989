"""`jaxengine simulate --ray local` against the single-process run: wall time at 10,000 cycles, and
bit-identity of the two files.

The same dmb-i4 map (40 points x 250 recorded cycles, seed 3) runs as `jaxengine simulate --out
run.h5` (one process, one XLA device a core) and as `--out run.zarr --ray local` (a local Ray
cluster, one worker a core, each task with the driver's device count), both with the compilation
cache warm (a first run fills it and is not counted); runs alternate so that a shared machine's
load drift hits both. Overhead: the Ray run's wall time over the single-process one, minus 1.
Writes benchmarks/results/cluster_overhead.json.

Run: python benchmarks/cluster_overhead.py [--rounds N] [--quick]
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


OUT = Path(__file__).resolve().parent / "results" / "cluster_overhead.json"
MAP = [
    "--engine",
    "dmb-i4",
    "--speed",
    "2000,2500,3000,3500,4000",
    "--intake-pressure",
    "0.5,0.6,0.7,0.8,0.9,0.95,1.0,1.05",
    "--cycles",
    "250",
    "--seed",
    "3",
    "--no-plot",
]
QUICK = ["--engine", "si-1cyl", "--speed", "2000,3000", "--cycles", "5", "--seed", "3", "--no-plot"]


def _breakdown(events: list[dict], start: float, end: float) -> dict:
    """Where the wall time of one run went (s), from its JAXENGINE_TIMINGS events: the phases
    follow each other, so they add up to the wall time."""
    first = {}
    for e in events:
        first.setdefault(e["event"], e)
    writes = [e for e in events if e["event"] == "batch_written"]
    write_s = sum(e["write_s"] for e in writes)
    last_write = writes[-1]["time"]
    if "ray_started" not in first:  # one process: start and imports, compute, write, the rest
        return {
            "start_import_compute_s": last_write - write_s - start,
            "write_s": write_s,
            "summary_and_exit_s": end - last_write,
        }
    r, sub, got = first["ray_started"], first["submitted"], first["received"]
    return {
        "driver_start_import_plan_s": r["time"] - r["init_s"] - r["import_s"] - start,
        "ray_import_s": r["import_s"],
        "ray_init_s": r["init_s"],
        "plan_submit_s": sub["time"] - r["time"],
        "worker_import_s": got["task_start"] - max(sub["time"], got["process_start"]),
        "worker_compute_s": got["compute_s"],
        "worker_fetch_s": got["fetch_s"],
        "result_to_object_store_s": got["ready"] - got["task_end"],
        "result_get_s": got["got"] - got["ready"],
        "write_s": write_s,
        "summary_and_exit_s": end - last_write,
        "ray_shutdown_s (behind the summary)": first["ray_stopped"]["shutdown_s"],
        "worker_started_before_submit_s": sub["time"] - got["process_start"],
        "worker_compile_cache": {
            k: got[k] for k in ("cache_hits", "cache_misses", "compile_s", "cache_read_s")
        },
    }


def _run(args: list[str], env: dict) -> dict:
    timings = Path(env["JAXENGINE_TIMINGS"])
    timings.unlink(missing_ok=True)
    t, start = time.perf_counter(), time.time()
    p = subprocess.run(
        [sys.executable, "-c", "import jaxengine_start; jaxengine_start.main()", "simulate", *args],
        env=env,
        capture_output=True,
        text=True,
    )
    wall, end = time.perf_counter() - t, time.time()
    if p.returncode != 0:
        raise SystemExit(p.stderr[-3000:])
    events = [json.loads(line) for line in timings.read_text().splitlines()]
    writes = [e for e in events if e["event"] == "batch_written"]
    return {
        "wall_s": wall,
        "batches": len(writes),
        "write_s": sum(e["write_s"] for e in writes),
        "breakdown": _breakdown(events, start, end),
    }


def _identical(h5: Path, store: Path) -> bool:
    import h5py
    import numpy as np
    import zarr

    z = zarr.open_group(store, mode="r")
    with h5py.File(h5) as f:
        names = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        return all(
            np.array_equal(np.asarray(z[n][...]), f[n][()], equal_nan=True)
            for n in names
            if n != "spec"
        )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="a 10-cycle si-1cyl map (a smoke test)")
    args = ap.parse_args()
    flags = QUICK if args.quick else MAP
    work = Path(tempfile.mkdtemp(prefix="cluster-overhead-"))
    env = dict(os.environ, JAXENGINE_CACHE_DIR=str(work / "cache"))
    env["JAXENGINE_TIMINGS"] = str(work / "timings.jsonl")
    # Ray's object store at 2 GB (one 10,000-cycle batch is ~0.9 GB): the memory is shared.
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    env["RAY_DEFAULT_OBJECT_STORE_MEMORY_PROPORTION"] = f"{min(0.3, 2e9 / memory):.4f}"
    h5, store = work / "run.h5", work / "run.zarr"
    load = [os.getloadavg()[0]]
    _run([*flags, "--out", h5, "--overwrite"], env)  # fills the compilation cache
    single, ray = [], []
    for _ in range(args.rounds):
        single.append(_run([*flags, "--out", h5, "--overwrite"], env))
        ray.append(_run([*flags, "--out", store, "--overwrite", "--ray", "local"], env))
        load.append(os.getloadavg()[0])
    s = statistics.median(r["wall_s"] for r in single)
    r = statistics.median(x["wall_s"] for x in ray)
    n_ops = 2 if args.quick else 40
    cycles = n_ops * int(flags[flags.index("--cycles") + 1])
    result = {
        "question": "jaxengine simulate --ray local against one process: wall time, bit-identity",
        "map": " ".join(flags),
        "recorded_cycles": cycles,
        "cpus": os.cpu_count(),
        "single_process": single,
        "ray_local": ray,
        "single_s_median": s,
        "ray_s_median": r,
        "overhead": r / s - 1,
        "bit_identical": _identical(h5, store),
        "load_average_1min": load,
        "note": "the machine is shared (2 cores): a load average above 2 means other work ran "
        "alongside; a local Ray cluster starts its head and workers (and imports jax in each) "
        "within the timed run. breakdown: the phases of each run in order (they add up to its "
        "wall time); the console command starts Ray before it imports jaxengine, so "
        "ray_init_s is what was left to wait for, and worker_import_s what the worker still "
        "imported after the batch was submitted",
        "quick": args.quick,
        "targets": {"overhead_at_most": 0.15},
    }
    if not args.quick:
        OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
