"""Reverse-mode gradient cost of the simulator as a ratio to the forward pass, with memory.

A 100-cycle batch (10 dmb-i4 operating points x 10 recorded cycles, float32): d(sum IMEP)/d(spec)
w.r.t. every spec array, against the forward pass, compile apart; XLA's temp-buffer sizes from
the compiled executables. Writes benchmarks/results/gradient_cost.json.

Run: python benchmarks/gradient_cost.py
"""

import json
import time
from pathlib import Path

import diffrax
import jax
import jax.numpy as jnp

import jaxengine as je


def measure() -> dict:
    """Time forward and reverse mode on the 100-cycle batch (in the current dtype)."""
    spec = je.presets.get("dmb-i4")
    n_ops = 10
    ops = je.OperatingPoint(speed_rpm=jnp.linspace(1500.0, 4000.0, n_ops),
                            intake_pressure_bar=jnp.linspace(0.5, 1.0, n_ops))
    keys = jax.random.split(jax.random.key(1), n_ops)

    def loss(s):
        res = jax.vmap(lambda o, k: je.simulate(s, o, n_cycles=10, key=k))(ops, keys)
        return jnp.sum(res.imep_pa) / 1e5

    out = {"jax": jax.__version__, "diffrax": diffrax.__version__, "device": str(jax.devices()[0]),
           "cycles": n_ops * 10}
    for name, fn in (("forward", jax.jit(loss)), ("gradient", jax.jit(jax.grad(loss)))):
        t0 = time.perf_counter()
        compiled = fn.lower(spec).compile()
        out[name + "_compile_s"] = time.perf_counter() - t0
        jax.block_until_ready(compiled(spec))
        t0 = time.perf_counter()
        for _ in range(3):
            jax.block_until_ready(compiled(spec))
        out[name + "_s"] = (time.perf_counter() - t0) / 3
        try:
            ma = compiled.memory_analysis()
            out[name + "_temp_mb"] = ma.temp_size_in_bytes / 2**20
        except Exception as err:  # backend-dependent
            out[name + "_temp_mb"] = f"unavailable: {err}"
    out["ratio"] = out["gradient_s"] / out["forward_s"]
    out["target_ratio_max"] = 5.0
    return out


def main():
    out = measure()
    print(json.dumps(out, indent=2))
    path = Path(__file__).resolve().parent / "results" / "gradient_cost.json"
    path.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
