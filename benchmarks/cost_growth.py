"""How time, memory and storage grow with cycles, cylinders, output resolution and parameters, for
the forward pass, the gradient and a fit: three sizes on each axis, the others at the base.

One operating point (2000 rpm, 0.8 bar), float32, one CPU device, 1 deg solver step, 1 warm-up
cycle. Base: dmb-i4 cut to 2 cylinders, 4 recorded cycles, 2 deg output step, 4 parameters.
- forward: `je.simulate` jitted; time per call after compiling (median), XLA's temp buffers
  (`memory_analysis`), storage: the bytes of every result field (what a dataset stores a point).
- gradient: reverse mode of the summed IMEP w.r.t. `parameters` scale factors, each multiplying
  one spec array (the first N float arrays of the spec).
- fit: five Adam steps (optax) of a least-squares IMEP fit on those parameters, per step; at
  three cycle counts only (a step is a gradient plus the optimiser's update, which is O(params)).
Cylinders: dmb-i4 with 1, 2 or 4 of its cylinders (firing angles and crank throws kept).
Writes benchmarks/results/cost_growth.json after each measurement, with the load average.

`--summarise` (also run after the measurements) adds the growth exponents (the slope of
log(cost) on log(size) over the three sizes; output resolution as samples a cycle, 1/step) and
what 10^8 cycles would cost, from this machine's batched throughput
(benchmarks/results/generate_dataset.json) and the Ray overhead (cluster_overhead.json).

Run: python benchmarks/cost_growth.py [--quick] [--summarise]
"""

import argparse
import dataclasses
import json
import os
import platform
import statistics
import time
from pathlib import Path


os.environ.setdefault("JAX_PLATFORMS", "cpu")
import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxengine as je


OUT = Path(__file__).resolve().parent / "results" / "cost_growth.json"
BASE = {"cylinders": 2, "cycles": 4, "output_step_deg": 2.0, "parameters": 4}
AXES = {
    "cycles": [2, 4, 8],
    "cylinders": [1, 2, 4],
    "output_step_deg": [4.0, 2.0, 1.0],
    "parameters": [1, 4, 16],
}
OP = je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.8)
KW = {"step_deg": 1.0, "warmup_cycles": 1}


def engine(n_cyl: int):
    """dmb-i4 with its first `n_cyl` cylinders in firing order (each on its own throw)."""
    spec = je.presets.get("dmb-i4")
    if n_cyl == 4:
        return spec
    order = [0, 2, 3, 1][:n_cyl]  # cylinders 1, 3, 4, 2: the firing order
    g = spec.geometry
    firing = tuple(float(np.asarray(g.firing_angles_deg)[i]) for i in order)
    c = spec.crank
    masses = tuple(int(np.asarray(c.cylinder_mass)[i]) for i in order)
    return dataclasses.replace(
        spec,
        geometry=dataclasses.replace(g, firing_angles_deg=firing),
        crank=dataclasses.replace(c, cylinder_mass=masses),
    )


def _scaled(spec, theta):
    """`spec` with its first `len(theta)` float arrays multiplied by `theta`."""
    leaves, tree = jax.tree.flatten(spec)
    k = 0
    out = []
    for x in leaves:
        if k < theta.shape[0] and eqx_float(x):
            out.append(x * theta[k])
            k += 1
        else:
            out.append(x)
    return jax.tree.unflatten(tree, out)


def eqx_float(x) -> bool:
    return isinstance(x, jax.Array | np.ndarray) and jnp.issubdtype(x.dtype, jnp.floating)


def _time(f, *args, repeats: int) -> float:
    jax.block_until_ready(f(*args))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(f(*args))
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _compiled(fn, *args):
    t = time.perf_counter()
    c = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t
    m = c.memory_analysis()
    temp = getattr(m, "temp_size_in_bytes", 0) if m is not None else 0
    return c, compile_s, int(temp)


def measure(size: dict, *, what: tuple[str, ...], repeats: int) -> dict:
    spec = engine(size["cylinders"])
    n_cycles, n_par = size["cycles"], size["parameters"]
    kw = {**KW, "output_step_deg": size["output_step_deg"]}
    key = jax.random.key(0)
    theta0 = jnp.ones(n_par)

    def forward(theta):
        return je.simulate(_scaled(spec, theta), OP, n_cycles=n_cycles, key=key, **kw)

    def loss(theta, target):
        return jnp.mean((forward(theta).imep_pa - target) ** 2) / 1e10

    out: dict = {"size": dict(size)}
    c, cs, temp = _compiled(forward, theta0)
    res = c(theta0)
    stored = sum(np.asarray(x).nbytes for x in jax.tree.leaves(res))
    out["forward"] = {
        "compile_s": cs,
        "s": _time(c, theta0, repeats=repeats),
        "temp_mb": temp / 2**20,
        "stored_kb": stored / 1024,
    }
    target = res.imep_pa * 1.02
    if "gradient" in what:
        g, cs, temp = _compiled(jax.grad(loss), theta0, target)
        out["gradient"] = {
            "compile_s": cs,
            "s": _time(g, theta0, target, repeats=repeats),
            "temp_mb": temp / 2**20,
        }
    if "fit" in what:
        opt = optax.adam(1e-2)

        def step(theta, state):
            value, grad = jax.value_and_grad(loss)(theta, target)
            updates, state = opt.update(grad, state, theta)
            return optax.apply_updates(theta, updates), state, value

        state = opt.init(theta0)
        f, cs, temp = _compiled(step, theta0, state)
        theta, losses = theta0, []
        t = time.perf_counter()
        for _ in range(5):
            theta, state, value = f(theta, state)
            losses.append(float(value))
        out["fit"] = {
            "compile_s": cs,
            "s_per_step": (time.perf_counter() - t) / 5,
            "temp_mb": temp / 2**20,
            "loss_first_last": [losses[0], losses[-1]],
        }
    return out


METRICS = (
    ("forward", "s"),
    ("forward", "temp_mb"),
    ("forward", "stored_kb"),
    ("gradient", "s"),
    ("gradient", "temp_mb"),
    ("fit", "s_per_step"),
)


def summarise(result: dict) -> dict:
    """Growth exponents per axis and metric, and the cost of 10^8 cycles (see the docstring)."""
    growth: dict = {}
    for axis, rows in result["axes"].items():
        if len(rows) < 3:
            continue
        size = [r["size"][axis] for r in rows]
        x = np.log([1.0 / v if axis == "output_step_deg" else v for v in size])
        for part, key in METRICS:
            y = [r.get(part, {}).get(key) for r in rows]
            if all(v is not None and v > 0 for v in y):
                slope = float(np.polyfit(x, np.log(y), 1)[0])
                growth.setdefault(axis, {})[f"{part}_{key}"] = round(slope, 2)
    here = OUT.parent
    gen = json.loads((here / "generate_dataset.json").read_text())
    rate = float(gen["recorded_cycles_per_s_steady"])  # dmb-i4, every core of this machine
    n = 1e8
    out = {
        "growth_exponents": growth,
        "cycles": n,
        "cpu_node": {
            "source": "benchmarks/results/generate_dataset.json (dmb-i4, batched, "
            f"{gen['cpus']} cores, step {gen['step_deg']} deg, "
            f"output {gen['output_step_deg']} deg)",
            "recorded_cycles_per_s": rate,
            "hours_on_nodes": {str(k): round(n / (rate * k) / 3600, 2) for k in (1, 10, 100)},
            "stored_tb_its_fields": round(gen["file_bytes"] / gen["recorded_cycles"] * n / 1e12, 2),
        },
    }
    rows = {
        a: {json.dumps(r["size"], sort_keys=True): r for r in rs}
        for a, rs in result["axes"].items()
    }
    cyl = rows.get("cylinders", {})
    res = rows.get("output_step_deg", {})
    four = next((r for r in cyl.values() if r["size"]["cylinders"] == 4), None)
    fine = next((r for r in res.values() if r["size"]["output_step_deg"] == 1.0), None)
    base = next((r for r in res.values() if r["size"]["output_step_deg"] == 2.0), None)
    if four and fine and base:
        per_cycle = four["forward"]["stored_kb"] * 1024 / four["size"]["cycles"]
        per_cycle *= fine["forward"]["stored_kb"] / base["forward"]["stored_kb"]
        out["stored_tb_every_field_4cyl_1deg"] = round(per_cycle * n / 1e12, 2)
    if base and "gradient" in base:
        ratio = base["gradient"]["s"] / base["forward"]["s"]
        out["gradient_over_forward"] = round(ratio, 1)
        out["gradient_hours_on_one_node"] = round(ratio * n / rate / 3600, 1)
    ray = here / "cluster_overhead.json"
    if ray.exists():
        r = json.loads(ray.read_text())
        out["ray_local_overhead_at_10k_cycles"] = round(r["overhead"], 3)
        out["ray_fixed_s"] = round(r["ray_s_median"] - r["single_s_median"], 1)
    out["gpu"] = (
        "not measured on this machine: hours = 1e8 / (R x N) / 3600 with R the cycles/s one GPU "
        "gives in benchmarks/device_throughput.py"
    )
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="the cycles axis only, forward only")
    ap.add_argument("--summarise", action="store_true", help="only (re)write the summary")
    args = ap.parse_args()
    if args.summarise:
        result = json.loads(OUT.read_text())
        result["summary"] = summarise(result)
        OUT.write_text(json.dumps(result, indent=1) + "\n")
        print(json.dumps(result["summary"], indent=1))
        return
    result = {
        "question": "how time, memory and storage grow with cycles, cylinders, output "
        "resolution and parameters, for the forward pass, the gradient and a fit",
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "dtype": str(jnp.zeros(1).dtype),
        "operating_point": {"speed_rpm": 2000.0, "intake_pressure_bar": 0.8},
        "options": KW,
        "base": BASE,
        "load_average_1min_start": os.getloadavg()[0],
        "note": "one operating point on one CPU device; the machine is shared (2 cores): a load "
        "average above 2 means other work ran alongside, and the times are then upper bounds",
        "quick": args.quick,
        "axes": {},
    }
    done: dict = {}
    for axis, values in AXES.items():
        if args.quick and axis != "cycles":
            continue
        rows = []
        for v in values:
            size = {**BASE, axis: v}
            key = json.dumps(size, sort_keys=True)
            what = () if args.quick else ("gradient",)
            if axis == "cycles" and not args.quick:
                what = ("gradient", "fit")
            if key in done and set(what) <= set(done[key]):
                rows.append(done[key])
                continue
            row = measure(size, what=what, repeats=1 if args.quick else 3)
            row["load_average_1min"] = os.getloadavg()[0]
            done[key] = row
            rows.append(row)
            result["axes"][axis] = rows
            print(axis, v, json.dumps({k: row[k] for k in row if k != "size"}), flush=True)
            OUT.write_text(json.dumps(result, indent=1) + "\n")
        result["axes"][axis] = rows
    result["load_average_1min_end"] = os.getloadavg()[0]
    result["summary"] = summarise(result)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print("wrote", OUT)


if __name__ == "__main__":
    main()
