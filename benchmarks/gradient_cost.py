"""Reverse-mode gradient cost of the simulator as a ratio to the forward pass, with memory.

A 100-cycle batch (10 dmb-i4 operating points x 10 recorded cycles, float32): d(sum IMEP)/d(spec)
w.r.t. every spec array, against the forward pass, compile apart; XLA's temp-buffer sizes from
the compiled executables; forward and gradient runs alternate (4 rounds, medians) so that a
shared machine's load drift hits both. Writes benchmarks/results/gradient_cost.json.

Where the time goes: the compiled step loops (one loop iteration = one output interval of
`output_step_deg / step_deg` solver steps) are read from the optimised HLO: XLA kernels
("fusions") per iteration of the forward loop, the loop the gradient's forward sweep runs and
its backward loop, the backward's kernels attributed to the innermost jaxengine function of
each kernel's root op. On this CPU the loops are bound by the per-kernel cost of tiny
[lanes, cylinders] arrays, so the kernel count is the machine-independent part of the ratio.

One gradient per `LinearlyImplicitTrapezoid(adjoint=...)` (the first named is the headline),
each checked against the "recompute" one (the former only reverse mode) to rounding.

Run: python benchmarks/gradient_cost.py [store recompute packed]
"""

import collections
import json
import os
import re
import sys
import time
from pathlib import Path

import diffrax
import jax
import jax.numpy as jnp

import jaxengine as je


def _computations(text):
    comps, cur = {}, None
    for line in text.split("\n"):
        m = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if m and not line.startswith(" "):
            cur = comps.setdefault(m.group(1), [])
        elif cur is not None:
            cur.append(line)
    return comps


def _frames(text):
    """stack_frame_id -> innermost (file, function) frames, from the HLO's stack-frame tables."""
    files, funcs, locs, frames, sec = {}, {}, {}, {}, None
    for line in text.split("\n"):
        s = line.strip()
        if s in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            sec = s
            continue
        m = re.match(r"(\d+) (.*)", s)
        if sec is None or not m:
            if s.startswith("%") and sec == "StackFrames":
                break
            continue
        i, v = int(m.group(1)), m.group(2)
        if sec == "FileNames":
            files[i] = v.strip('"').split("/")[-1]
        elif sec == "FunctionNames":
            funcs[i] = v.strip('"')
        elif sec == "FileLocations":
            mm = re.search(r"file_name_id=(\d+) function_name_id=(\d+)", v)
            assert mm is not None, v
            locs[i] = (files[int(mm.group(1))], funcs[int(mm.group(2))])
        else:
            mm = re.search(r"file_location_id=(\d+)(?: parent_frame_id=(\d+))?", v)
            assert mm is not None, v
            frames[i] = (int(mm.group(1)), int(mm.group(2)) if mm.group(2) else None)

    def innermost(fid):
        seen = set()
        while fid in frames and fid not in seen:
            seen.add(fid)
            loc, parent = frames[fid]
            if locs[loc][0] not in ("gradient_cost.py", "_prebuilt.py", "_module.py"):
                return locs[loc][1]
            fid = parent
        return "?"

    return innermost


def loop_profile(compiled, trip_count):
    """Kernels per iteration of each compiled loop with `trip_count` iterations, and for the
    largest such loop (the backward one in a gradient) the kernels per jaxengine function."""
    text = compiled.as_text()
    comps = _computations(text)
    out = []
    for line in text.split("\n"):
        m = re.search(r"while\(.*body=%([\w.\-]+).*\"known_trip_count\":\{\"n\":\"(\d+)", line)
        if m and int(m.group(2)) == trip_count:
            out.append((m.group(1), sum(" fusion(" in x for x in comps[m.group(1)])))
    innermost = _frames(text)
    by_function = collections.Counter()
    for x in comps[max(out, key=lambda t: t[1])[0]] if out else []:
        if " fusion(" in x:
            f = re.search(r"stack_frame_id=(\d+)", x)
            by_function[innermost(int(f.group(1))) if f else "?"] += 1
    return [n for _, n in out], dict(by_function.most_common(12))


ADJOINTS = ("packed", "recompute", "store")  # the headline first; "recompute" is the default


def measure(adjoints=ADJOINTS) -> dict:
    """Time forward and reverse mode (one gradient per `LinearlyImplicitTrapezoid.adjoint`) on
    the 100-cycle batch (in the current dtype); the top-level figures are the first adjoint's."""
    spec = je.presets.get("dmb-i4")
    n_ops = 10
    ops = je.OperatingPoint(
        speed_rpm=jnp.linspace(1500.0, 4000.0, n_ops),
        intake_pressure_bar=jnp.linspace(0.5, 1.0, n_ops),
    )
    keys = jax.random.split(jax.random.key(1), n_ops)

    def loss(s, adjoint):
        solver = je.LinearlyImplicitTrapezoid(adjoint=adjoint)
        res = jax.vmap(lambda o, k: je.simulate(s, o, n_cycles=10, key=k, solver=solver))(ops, keys)
        return jnp.sum(res.imep_pa) / 1e5

    out = {
        "jax": jax.__version__,
        "diffrax": diffrax.__version__,
        "device": str(jax.devices()[0]),
        "cycles": n_ops * 10,
        "adjoint": adjoints[0],
        "load_average_start": os.getloadavg()[0],
    }
    fns = {"forward": jax.jit(lambda s: loss(s, adjoints[0]))}
    for a in adjoints:
        fns[a] = jax.jit(jax.grad(lambda s, a=a: loss(s, a)))
    compiled_fns, stats, grads = {}, {}, {}
    for name, fn in fns.items():
        st = stats[name] = {}
        t0 = time.perf_counter()
        compiled = compiled_fns[name] = fn.lower(spec).compile()
        st["compile_s"] = time.perf_counter() - t0
        grads[name] = jax.block_until_ready(compiled(spec))
        st["kernels_per_loop_iteration"], top = loop_profile(compiled, 720)
        if name != "forward":
            st["backward_kernels_by_function"] = top
        try:
            ma = compiled.memory_analysis()
            assert ma is not None
            st["temp_mb"] = ma.temp_size_in_bytes / 2**20
        except Exception as err:  # backend-dependent
            st["temp_mb"] = f"unavailable: {err}"
    # Forward and gradient runs alternate, so that all see the same load on a shared machine.
    times = {name: [] for name in compiled_fns}
    for _ in range(4):
        for name, compiled in compiled_fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(spec))
            times[name].append(time.perf_counter() - t0)
    for name, t in times.items():
        stats[name]["s"] = sorted(t)[len(t) // 2]  # median of 4 (upper middle)
        stats[name]["runs_s"] = t
    flat = lambda g: jnp.concatenate([jnp.ravel(x) for x in jax.tree_util.tree_leaves(g)])
    reference = flat(grads[adjoints[-1] if "recompute" not in grads else "recompute"])
    for a in adjoints:
        st = stats[a]
        st["ratio_per_round"] = [g / f for g, f in zip(times[a], times["forward"])]
        st["ratio"] = st["s"] / stats["forward"]["s"]
        diff = jnp.abs(flat(grads[a]) - reference)
        st["max_abs_diff_vs_recompute"] = float(jnp.max(diff))
        st["max_diff_over_max_gradient"] = float(jnp.max(diff) / jnp.max(jnp.abs(reference)))
    for key, v in stats["forward"].items():
        out["forward_" + key] = v
    first = stats[adjoints[0]]
    for key in ("compile_s", "kernels_per_loop_iteration", "temp_mb", "s", "runs_s"):
        out["gradient_" + key] = first[key]
    out["gradient_backward_kernels_by_function"] = first["backward_kernels_by_function"]
    out["ratio_per_round"], out["ratio"] = first["ratio_per_round"], first["ratio"]
    out["by_adjoint"] = {a: stats[a] for a in adjoints}
    out["load_average_end"] = os.getloadavg()[0]
    out["target_ratio_max"] = 4.0
    return out


def main():
    out = measure(tuple(a for a in sys.argv[1:] if not a.startswith("-")) or ADJOINTS)
    print(json.dumps(out, indent=2))
    path = Path(__file__).resolve().parent / "results" / "gradient_cost.json"
    path.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
