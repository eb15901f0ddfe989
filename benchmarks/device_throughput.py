"""Batch-simulator throughput on one device (a GPU where jax has one, else the CPU).

    python benchmarks/device_throughput.py [--sizes 1e4,1e5,1e6] [--out PATH]

Four-cylinder (dmb-i4) recorded cycles per second, float32, 1 deg steps, 10 recorded cycles per
operating point (3 warm-up cycles simulated, not counted), operating points on a Latin hypercube
over 1500-4000 rpm and 0.4-1.0 bar, batches of 10^4 to 10^6 recorded cycles in chunks of at most
`--chunk` points per jitted call (the device's memory bounds one call; chunks run back to back).
Compile time is reported apart; each size runs twice and the faster run counts. Writes
benchmarks/results/device_throughput_<platform>.json. On a CPU the default sizes stop at 10^4
(10^6 cycles take minutes there); `--sizes` sets them. The GPU run is meant for the `device`
machine: `pip install -e ".[cuda]"` there first.
"""

import argparse
import json
import os
import time
from pathlib import Path

import jax
import numpy as np

import jaxengine as je


HERE = Path(__file__).resolve().parent
N_CYCLES = 10


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default=None, help="recorded cycles per batch, comma list")
    ap.add_argument("--chunk", type=int, default=1 << 15, help="points per jitted call")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    device = jax.devices()[0]
    gpu = device.platform != "cpu"
    sizes = [int(float(s)) for s in (args.sizes or ("1e4,1e5,1e6" if gpu else "1e4")).split(",")]
    spec = je.presets.get("dmb-i4")

    @jax.jit
    def run(ops, keys):
        one = lambda o, k: je.simulate(spec, o, n_cycles=N_CYCLES, key=k, step_deg=1.0).imep_pa
        return jax.vmap(one)(ops, keys)

    out = {
        "jax": jax.__version__,
        "device": str(device),
        "platform": device.platform,
        "dtype": "float32",
        "cycles_per_point": N_CYCLES,
        "chunk_points": args.chunk,
        "load_average_start": os.getloadavg()[0],
        "runs": [],
    }
    for size in sizes:
        n_points = max(size // N_CYCLES, 1)
        chunk = min(n_points, args.chunk)
        ops = je.maps.latin_hypercube(
            chunk, key=jax.random.key(0), speed_rpm=(1500.0, 4000.0), intake_pressure_bar=(0.4, 1.0)
        )
        keys = jax.random.split(jax.random.key(1), chunk)
        t0 = time.perf_counter()
        jax.block_until_ready(run(ops, keys))
        compile_s = time.perf_counter() - t0
        n_calls = -(-n_points // chunk)
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            for _ in range(n_calls):
                imep = run(ops, keys)
            jax.block_until_ready(imep)
            times.append(time.perf_counter() - t0)
        cycles = n_calls * chunk * N_CYCLES
        mem = device.memory_stats() if gpu else None
        row = {
            "recorded_cycles": cycles,
            "points_per_call": chunk,
            "calls": n_calls,
            "compile_s": compile_s,
            "run_s": min(times),
            "cycles_per_s": cycles / min(times),
            "finite": bool(np.all(np.isfinite(np.asarray(imep)))),
            "peak_bytes": None if not mem else mem.get("peak_bytes_in_use"),
        }
        print(row, flush=True)
        out["runs"].append(row)
    out["load_average_end"] = os.getloadavg()[0]
    path = (
        Path(args.out)
        if args.out
        else HERE / "results" / f"device_throughput_{device.platform}.json"
    )
    path.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
