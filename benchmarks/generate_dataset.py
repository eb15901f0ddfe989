"""How long does generating 100,000 cycles of dmb-i4 into HDF5 take, and how much of it is writing?

The pipeline is `jaxengine simulate`'s: a Latin hypercube over speed, intake pressure and spark,
`je.maps.iterate_batches` (64-lane vmap, keys from (seed, index)), the dataset sensors (60-2 wheel,
1 MHz timer), `je.io.DatasetWriter` (contiguous HDF5, flushed per batch). Stored per operating point:
`pressure` of every cylinder (float32, 1 deg), the labels (`mfb50_deg`, `imep_pa`, `pmax_pa`,
`pmax_deg`, `misfire`, `bmep_pa`, `trapped_mass`, `wiebe`), the time base (`crank_angle_deg`,
`cycle_start_s`, `cycle_duration_s`, `cylinder_phase_deg`, `result`) and the wheel's
`tooth_time` (float64, as edge times must be), `tooth_index`, `tooth_angle_deg`, `tooth_cycle`.

Baselines measured in the same run:
- simulation: a Python loop of jitted `je.simulate` calls, one operating point each (timed on a
  subsample, extrapolated);
- writing: h5py with the usual gzip(4)+shuffle chunking, on the same pressure arrays (timed on a
  subsample of batches, extrapolated; its compression ratio reported).

    python benchmarks/generate_dataset.py            # the full run (writes and then deletes the file)
    python benchmarks/generate_dataset.py --quick    # 2 batches, to check the script
"""

import argparse
import json
import os
import platform
import tempfile
import time

import diffrax
import h5py
import jax
import numpy as np

import jaxengine as je
import jaxengine.io as jio
import jaxengine.maps as maps


FIELDS = [
    "pressure",
    "mfb50_deg",
    "imep_pa",
    "pmax_pa",
    "pmax_deg",
    "misfire",
    "bmep_pa",
    "trapped_mass",
    "wiebe",
    "crank_angle_deg",
    "cycle_start_s",
    "cycle_duration_s",
    "cylinder_phase_deg",
    "result",
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ops", type=int, default=1024)
    ap.add_argument("--cycles", type=int, default=98)  # 1024 x 98 = 100,352 recorded cycles
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--out", default=os.path.join(os.path.dirname(__file__), "results", "generate_dataset.json")
    )
    args = ap.parse_args()
    n_ops = 2 * maps.LANES if args.quick else args.ops
    n_cycles = 5 if args.quick else args.cycles
    spec = je.presets.get("dmb-i4")
    ops = maps.latin_hypercube(
        n_ops,
        key=jax.random.key(0),
        speed_rpm=(1000.0, 5000.0),
        intake_pressure_bar=(0.3, 1.0),
        spark_advance_deg=(10.0, 40.0),
    )
    options = {"step_deg": 0.5, "output_step_deg": 1.0, "warmup_cycles": 3}
    tmp = tempfile.mkdtemp(prefix="jaxengine-bench-")
    path = os.path.join(tmp, "bench.h5")
    print(
        f"jax {jax.__version__}, diffrax {diffrax.__version__}, device {jax.devices()[0].device_kind}, "
        f"{os.cpu_count()} CPUs; {n_ops} ops x {n_cycles} cycles = {n_ops * n_cycles:,} cycles",
        flush=True,
    )

    # --- the pipeline ---------------------------------------------------------------------------
    load_start = os.getloadavg()[0]
    t0 = time.perf_counter()
    writer = jio.DatasetWriter(
        path,
        spec=spec,
        ops=ops,
        header={"seed": 0, "n_cycles": n_cycles, "engine": "dmb-i4", "options": options},
        fields=FIELDS,
    )
    sim_s, write_s, batch_s = 0.0, 0.0, []
    gen = maps.iterate_batches(
        spec,
        ops,
        n_cycles=n_cycles,
        seed=0,
        batch_size=maps.LANES,
        sensors=maps.DatasetSensors(),
        **options,
    )
    keep = []
    while True:
        t = time.perf_counter()
        try:
            idx, res, sens = next(gen)
        except StopIteration:
            break
        jax.block_until_ready(res)
        t_sim = time.perf_counter() - t
        t = time.perf_counter()
        writer.write(idx, res, sens)
        t_write = time.perf_counter() - t
        sim_s += t_sim
        write_s += t_write
        batch_s.append(t_sim)
        if len(keep) < 2:
            keep.append(np.asarray(res.pressure))
        print(
            f"  batch {len(batch_s):3d}: simulate+sensors {t_sim:6.2f} s, write {t_write:5.2f} s",
            flush=True,
        )
    total_s = time.perf_counter() - t0
    size = os.path.getsize(path)
    steady = float(np.median(batch_s[1:])) if len(batch_s) > 1 else batch_s[0]
    compile_s = max(batch_s[0] - steady, 0.0)
    ds = jio.load(path, ops=[n_ops - 1])
    assert ds.result.pressure.shape == (1, n_cycles, 4, 720)
    os.remove(path)

    # --- baseline: writing with gzip+shuffle chunks ------------------------------------------------
    t = time.perf_counter()
    with h5py.File(os.path.join(tmp, "gzip.h5"), "w") as f:
        d = f.create_dataset(
            "pressure",
            shape=(len(keep) * maps.LANES, *keep[0].shape[1:]),
            dtype=np.float32,
            chunks=(1, *keep[0].shape[1:]),
            compression="gzip",
            compression_opts=4,
            shuffle=True,
        )
        for j, p in enumerate(keep):
            d[j * maps.LANES : (j + 1) * maps.LANES] = p
    gzip_s = time.perf_counter() - t
    gzip_ratio = sum(p.nbytes for p in keep) / os.path.getsize(os.path.join(tmp, "gzip.h5"))
    os.remove(os.path.join(tmp, "gzip.h5"))
    gzip_total_s = gzip_s * n_ops / (len(keep) * maps.LANES)

    # --- baseline: one jitted simulate per operating point ------------------------------------------
    one = jax.jit(lambda o, k: je.simulate(spec, o, n_cycles=n_cycles, key=k, **options))
    sub = 4
    t = time.perf_counter()
    jax.block_until_ready(one(maps.index(ops, 0), maps.op_key(0, 0)))
    loop_compile_s = time.perf_counter() - t
    t = time.perf_counter()
    for i in range(1, sub + 1):
        jax.block_until_ready(one(maps.index(ops, i), maps.op_key(0, i)))
    loop_per_op = (time.perf_counter() - t) / sub
    os.rmdir(tmp)

    cycles = n_ops * n_cycles
    result = {
        "question": "wall time to generate 100,000 dmb-i4 cycles into HDF5, and the share spent writing",
        "jax": jax.__version__,
        "diffrax": diffrax.__version__,
        "jaxengine": je.__version__,
        "device": jax.devices()[0].device_kind,
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "dtype": str(np.asarray(ds.result.pressure).dtype),
        "n_ops": n_ops,
        "n_cycles": n_cycles,
        "recorded_cycles": cycles,
        "warmup_cycles_per_op": options["warmup_cycles"],
        "step_deg": options["step_deg"],
        "output_step_deg": options["output_step_deg"],
        "lanes": maps.LANES,
        "batches": len(batch_s),
        "stored_result_fields": FIELDS,
        "stored_sensor_fields": [
            "tooth_time (float64)",
            "tooth_index",
            "tooth_angle_deg",
            "tooth_cycle",
        ],
        "layout": "contiguous, allocated at creation, uncompressed (batch writes touch no metadata)",
        "total_s": round(total_s, 2),
        "simulate_and_sensors_s": round(sim_s, 2),
        "write_s": round(write_s, 2),
        "write_fraction": round(write_s / total_s, 4),
        "compile_s_estimate": round(compile_s, 2),
        "steady_batch_s": round(steady, 3),
        "recorded_cycles_per_s_total": round(cycles / total_s, 1),
        "recorded_cycles_per_s_steady": round(maps.LANES * n_cycles / steady, 1),
        "file_bytes": size,
        "baseline_gzip4_shuffle_write_s_extrapolated": round(gzip_total_s, 2),
        "baseline_gzip4_shuffle_ratio": round(gzip_ratio, 3),
        "baseline_loop_compile_s": round(loop_compile_s, 2),
        "baseline_loop_s_per_op": round(loop_per_op, 3),
        "baseline_loop_total_s_extrapolated": round(loop_compile_s + loop_per_op * n_ops, 1),
        "load_average_1min_start_end": [round(load_start, 2), round(os.getloadavg()[0], 2)],
        "note": "the machine is shared: a load average above the 2 CPUs means other work ran alongside",
        "quick": bool(args.quick),
        "targets": {"total_s_under": 120, "write_fraction_under": 0.10},
    }
    print(json.dumps(result, indent=2))
    if not args.quick:
        os.makedirs(os.path.dirname(args.out), exist_ok=True)
        with open(args.out, "w") as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")


if __name__ == "__main__":
    main()
