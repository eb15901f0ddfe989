"""How long does `jaxengine simulate` take to generate 100,000 dmb-i4 cycles into HDF5, and how
close does it come to the bare simulator's throughput at the same points?

The command is the console command (`jaxengine_start.main`, as the `jaxengine` script runs it: one
XLA CPU device per core) on a map file: a 1,000-point Latin hypercube over speed (1000-5000 rpm),
intake pressure and spark, 100 recorded cycles each, every point at its speed's step
(`je.maps.step_for`), sensors on. Stored per operating point (`--fields`): the pressure of every
cylinder at 1 deg, every label (`mfb10/50/90_deg`, `imep_pa`, `pmax_pa`, `pmax_deg`, `misfire`,
`bmep_pa`, `trapped_mass`, `residual_fraction`, `mean_speed_rpm`, `wiebe`), the time base and crank
speed, and the wheel's `tooth_time` (float64), `tooth_index`, `tooth_angle_deg`, `tooth_cycle`. It runs twice, in fresh subprocesses with a
compilation cache of their own: cold (empty cache: tracing and compiling included) and warm.
Its throughput: the warm run's cycles after its first batch over the time after it (JAXENGINE_TIMINGS
gives when each batch was written and how long writing took).

In the same run, beside it:
- the bare simulator at the same points, as `benchmarks/simulate_throughput.py` runs it: a jitted
  vmap of `je.simulate` returning pressure, speed and result code, sharded over the same devices,
  chunks of 250 points per device, each point at the same step, compile time apart;
- writing with h5py's usual gzip(4)+shuffle chunking, on pressure arrays read back (a subsample,
  extrapolated; its compression ratio reported);
- a Python loop of jitted `je.simulate` calls, one operating point each (timed on a subsample,
  extrapolated).

    python benchmarks/generate_dataset.py            # the full run (writes and then deletes the file)
    python benchmarks/generate_dataset.py --quick    # 64 points x 5 cycles, to check the script
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


HERE = Path(__file__).resolve().parent
CLI = "from jaxengine_start import main; main()"
WARMUP = 3
# Stored: the pressure, every label and the time base (the state traces, temperature, masses,
# volume, ..., would be 6x the bytes), and the wheel's edges (the sensors).
FIELDS = [
    "pressure",
    "mfb10_deg",
    "mfb50_deg",
    "mfb90_deg",
    "imep_pa",
    "pmax_pa",
    "pmax_deg",
    "misfire",
    "bmep_pa",
    "trapped_mass",
    "residual_fraction",
    "mean_speed_rpm",
    "wiebe",
    "crank_angle_deg",
    "omega",
    "cycle_start_s",
    "cycle_duration_s",
    "cylinder_phase_deg",
    "result",
]


def _devices() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def run_cli(args, env, timings: Path) -> dict:
    """The console command in a subprocess: wall seconds, batch times, steady throughput."""
    timings.unlink(missing_ok=True)
    t0 = time.time()
    proc = subprocess.run(
        [sys.executable, "-c", CLI, *args],
        env={**env, "JAXENGINE_TIMINGS": str(timings)},
        capture_output=True,
        text=True,
    )
    wall = time.time() - t0
    if proc.returncode != 0:
        raise SystemExit(f"jaxengine {' '.join(args)} failed:\n{proc.stderr[-3000:]}")
    ev = [json.loads(x) for x in timings.read_text().splitlines()]
    batches = [e for e in ev if e["event"] == "batch_written"]
    done = next(e for e in ev if e["event"] == "done")["time"]
    first = batches[0]
    later = sum(e["points"] for e in batches[1:])
    return {
        "wall_s": round(wall, 2),
        "first_batch_s": round(first["time"] - t0, 2),
        "batches": len(batches),
        "write_s": round(sum(e["write_s"] for e in batches), 2),
        "points_after_first_batch": later,
        "after_first_batch_s": round(done - first["time"], 2),
        "load_average_1min_end": round(os.getloadavg()[0], 2),
        "_later_points": later,
        "_after_s": done - first["time"],
    }


def reference_child(ops_file: str, n_cycles: int) -> dict:
    """simulate_throughput.py's loop on the points in `ops_file`, each group at its step."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    import jaxengine as je

    spec = je.presets.get("dmb-i4")
    data = np.load(ops_file)
    devs = jax.devices()
    batch = NamedSharding(Mesh(np.array(devs), ("batch",)), PartitionSpec("batch"))
    total_run_s, total_cycles, compile_s, groups = 0.0, 0, 0.0, []
    for step, idx in je.maps.step_groups(data["speed_rpm"]).items():
        ops = je.OperatingPoint(**{k: jnp.asarray(data[k][idx]) for k in data.files})
        keys = jax.random.split(jax.random.key(0), len(idx))

        @jax.jit
        def run(ops, keys, step=step):
            res = jax.vmap(
                lambda o, k: je.simulate(
                    spec, o, n_cycles=n_cycles, key=k, step_deg=step, warmup_cycles=WARMUP
                )
            )(ops, keys)
            return res.pressure, res.omega, res.result

        chunk = min(len(idx), 250 * len(devs))
        chunk -= chunk % len(devs)
        starts = list(range(0, len(idx) - chunk + 1, chunk))  # whole chunks (one shape)
        put = lambda i, ops=ops, keys=keys, chunk=chunk: jax.device_put(
            (jax.tree_util.tree_map(lambda x: x[i : i + chunk], ops), keys[i : i + chunk]), batch
        )
        t0 = time.perf_counter()
        jax.block_until_ready(run(*put(0)))
        compile_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        for i in starts:
            out = run(*put(i))
        jax.block_until_ready(out)
        run_s = time.perf_counter() - t0
        total_run_s += run_s
        total_cycles += len(starts) * chunk * n_cycles
        groups.append(
            {"step_deg": step, "points": len(starts) * chunk, "chunk": chunk, "run_s": run_s}
        )
    return {
        "devices": len(devs),
        "groups": groups,
        "compile_plus_first_chunk_s": round(compile_s, 2),
        "run_s": round(total_run_s, 2),
        "cycles": total_cycles,
        "cycles_per_s": round(total_cycles / total_run_s, 1),
        "load_average_1min_end": round(os.getloadavg()[0], 2),
    }


def reference(ops_file: Path, n_cycles: int, devices: int) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={devices}"
    )
    proc = subprocess.run(
        [sys.executable, __file__, "--reference", str(ops_file), "--cycles", str(n_cycles)],
        env=env,
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-3000:])
    return json.loads([x for x in proc.stdout.splitlines() if x.startswith("RESULT ")][-1][7:])


def baselines(path: Path, ops, n_cycles: int, tmp: Path) -> dict:
    """gzip+shuffle writing of read-back pressure, and one jitted simulate per point."""
    import h5py
    import jax
    import numpy as np

    import jaxengine as je
    import jaxengine.io as jio
    import jaxengine.maps as maps

    n_ops = len(ops["speed_rpm"])
    sub = min(n_ops, 128)
    p = np.asarray(jio.load(str(path), ops=list(range(sub))).result.pressure)
    t = time.perf_counter()
    with h5py.File(tmp / "gzip.h5", "w") as f:
        d = f.create_dataset(
            "pressure",
            shape=p.shape,
            dtype=np.float32,
            chunks=(1, *p.shape[1:]),
            compression="gzip",
            compression_opts=4,
            shuffle=True,
        )
        for j in range(0, sub, 64):
            d[j : j + 64] = p[j : j + 64]
    gzip_s = time.perf_counter() - t
    ratio = p.nbytes / os.path.getsize(tmp / "gzip.h5")
    os.remove(tmp / "gzip.h5")

    spec = je.presets.get("dmb-i4")
    point = lambda i: je.OperatingPoint(**{k: float(v[i]) for k, v in ops.items()})
    step = lambda i: float(maps.step_for([ops["speed_rpm"][i]])[0])
    high = [i for i in range(n_ops) if step(i) == 1.0][:5]  # one step: one compile
    one = jax.jit(
        lambda o, k: je.simulate(spec, o, n_cycles=n_cycles, key=k, step_deg=1.0).pressure
    )
    t = time.perf_counter()
    jax.block_until_ready(one(point(high[0]), maps.op_key(0, 0)))
    loop_compile_s = time.perf_counter() - t
    t = time.perf_counter()
    for i in high[1:]:
        jax.block_until_ready(one(point(i), maps.op_key(0, i)))
    per_op = (time.perf_counter() - t) / max(len(high) - 1, 1)
    return {
        "baseline_gzip4_shuffle_write_s_extrapolated": round(gzip_s * n_ops / sub, 2),
        "baseline_gzip4_shuffle_ratio": round(ratio, 3),
        "baseline_loop_compile_s": round(loop_compile_s, 2),
        "baseline_loop_s_per_op": round(per_op, 3),
        "baseline_loop_total_s_extrapolated": round(loop_compile_s + per_op * n_ops, 1),
        "baseline_loop_note": "timed on points at 1 deg, extrapolated to all points",
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ops", type=int, default=1000)
    ap.add_argument("--cycles", type=int, default=100)  # 1000 x 100 = 100,000 recorded cycles
    ap.add_argument("--devices", type=int, default=_devices())
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--reference", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(HERE / "results" / "generate_dataset.json"))
    args = ap.parse_args()
    if args.reference:
        print("RESULT " + json.dumps(reference_child(args.reference, args.cycles)))
        return
    n_ops = 64 if args.quick else args.ops
    n_cycles = 5 if args.quick else args.cycles
    tmp = Path(tempfile.mkdtemp(prefix="jaxengine-bench-"))
    (tmp / "map.toml").write_text(
        f'engine = "dmb-i4"\ncycles = {n_cycles}\nseed = 0\n'
        f"[lhs]\nn = {n_ops}\nseed = 0\nspeed_rpm = [1000, 5000]\n"
        "intake_pressure_bar = [0.3, 1.0]\nspark_advance_deg = [10, 40]\n"
    )
    env = {
        **os.environ,
        "JAXENGINE_CACHE_DIR": str(tmp / "cache"),
        "JAXENGINE_CPU_DEVICES": str(args.devices),
    }
    for k in ("JAX_COMPILATION_CACHE_DIR", "JAXENGINE_NO_CACHE", "JAXENGINE_NO_PROGRAM_CACHE"):
        env.pop(k, None)
    h5 = tmp / "bench.h5"
    cli_args = ["simulate", "--map", str(tmp / "map.toml"), "--out", str(h5), "--overwrite"]
    cli_args += ["--fields", ",".join(FIELDS)]
    load_start = os.getloadavg()[0]
    print(f"{n_ops} ops x {n_cycles} cycles = {n_ops * n_cycles:,} cycles", flush=True)
    cold = run_cli(cli_args, env, tmp / "t.jsonl")
    print("cold", cold, flush=True)
    warm = run_cli(cli_args, env, tmp / "t.jsonl")
    print("warm", warm, flush=True)
    size = os.path.getsize(h5)

    import h5py
    import numpy as np

    import jaxengine.io as jio

    back = jio.load(str(h5), ops=[n_ops - 1])
    assert back.result.pressure.shape == (1, n_cycles, 4, 720)
    with h5py.File(h5) as f:

        def group(name: str) -> h5py.Group:
            g = f[name]
            assert isinstance(g, h5py.Group), name
            return g

        ops = {k: np.asarray(group("ops")[k]) for k in group("ops")}
        stored = sorted(group("result"))
        sensors = sorted(group("sensors/wheel")) if "sensors/wheel" in f else []
    np.savez(tmp / "ops.npz", **ops)
    ref = reference(tmp / "ops.npz", n_cycles, args.devices)
    print("reference", ref, flush=True)
    base = baselines(h5, ops, n_cycles, tmp)
    for p in tmp.rglob("*"):
        if p.is_file():
            p.unlink()

    import diffrax
    import jax

    import jaxengine as je
    from jaxengine.cli.simulate_run import default_batch_size

    cycles = n_ops * n_cycles
    steady = warm.pop("_later_points") * n_cycles / warm.pop("_after_s")
    cold.pop("_later_points")
    cold.pop("_after_s")
    steps = je.maps.step_for(ops["speed_rpm"])
    result = {
        "question": "wall time of jaxengine simulate generating 100,000 dmb-i4 cycles into HDF5, "
        "and its throughput beside the bare simulator's at the same points",
        "jax": jax.__version__,
        "diffrax": diffrax.__version__,
        "jaxengine": je.__version__,
        "device": jax.devices()[0].device_kind,
        "cpus": os.cpu_count(),
        "xla_cpu_devices": args.devices,
        "platform": platform.platform(),
        "dtype": "float32",
        "command": "jaxengine simulate --map map.toml --out bench.h5 --fields ... "
        "(1000-point LHS, 100 cycles)",
        "n_ops": n_ops,
        "n_cycles": n_cycles,
        "recorded_cycles": cycles,
        "warmup_cycles_per_op": WARMUP,
        "step_deg": float(np.max(steps)),
        "step_rule": {str(float(s)): int(np.sum(steps == s)) for s in np.unique(steps)},
        "output_step_deg": 1.0,
        "lanes": default_batch_size(n_cycles, args.devices) // args.devices,  # per device
        "batches": warm["batches"],
        "stored_result_fields": stored,
        "stored_sensor_fields": sensors,
        "layout": "contiguous, allocated at creation, uncompressed (batch writes touch no metadata)",
        "cold": cold,
        "warm": warm,
        "total_s": warm["wall_s"],
        "total_s_cold": cold["wall_s"],
        "write_s": warm["write_s"],
        "write_fraction": round(warm["write_s"] / warm["wall_s"], 4),
        "compile_s_estimate": round(cold["wall_s"] - warm["wall_s"], 2),
        "recorded_cycles_per_s_total": round(cycles / warm["wall_s"], 1),
        "recorded_cycles_per_s_steady": round(steady, 1),
        "simulate_throughput_same_points": ref,
        "ratio_to_simulate_throughput": round(steady / ref["cycles_per_s"], 3),
        "ratio_note": "the two ran one after the other on a shared machine: compare the loads "
        "(load_average_1min_end of the warm run, load_average_1min_reference)",
        "load_average_1min_reference": ref["load_average_1min_end"],
        "file_bytes": size,
        **base,
        "load_average_1min_start_end": [round(load_start, 2), round(os.getloadavg()[0], 2)],
        "note": "the machine is shared: a load average above the CPUs means other work ran "
        "alongside; total_s is the warm run (cache filled by the cold one)",
        "quick": bool(args.quick),
        "targets": {"total_s_under": 60, "write_fraction_under": 0.10, "ratio_at_least": 0.8},
    }
    print(json.dumps(result, indent=2))
    if not args.quick:
        os.makedirs(os.path.dirname(args.out), exist_ok=True)
        with open(args.out, "w") as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")


if __name__ == "__main__":
    main()
