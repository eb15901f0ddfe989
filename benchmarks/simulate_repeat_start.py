"""How soon does a repeat `jaxengine simulate` of the same shapes reach its first operating point?

The console command (`jaxengine_start.main`, as the `jaxengine` script runs it) in fresh
subprocesses on one small map (`--speed 1500 --cycles 2`, dmb-i4, sensors on), with a
compilation cache of its own (JAXENGINE_CACHE_DIR in a temporary folder):

1. cold: an empty cache (traces, compiles, writes the traced program and the executable);
2. warm: the same command again (reads the traced program, `je.maps.StoredProgram`, and the
   executable);
3. without the traced program (JAXENGINE_NO_PROGRAM_CACHE=1), twice: the second run has its
   executable from the cache but traces and lowers the program again, the state before programs
   were kept.

"First operating point": the first batch written to the file (JAXENGINE_TIMINGS), from the
subprocess's start; the small map's compute is a fraction of a second of it. `import jaxengine.cli`
alone is timed too: the floor no cache can remove. CPU seconds (the children's) beside wall
seconds, because the machine may be shared.

    python benchmarks/simulate_repeat_start.py   # -> results/simulate_repeat_start.json
"""

import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


HERE = Path(__file__).resolve().parent
ARGS = ["simulate", "--speed", "1500", "--cycles", "2", "--overwrite"]
CLI = "from jaxengine_start import main; main()"


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_cli(args: list[str], env: dict[str, str], timings: Path) -> dict:
    """Run the console command; wall and CPU seconds, and the first batch's time from its start."""
    timings.unlink(missing_ok=True)
    cpu0 = _children_cpu()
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
    events = [json.loads(x) for x in timings.read_text().splitlines()]
    first = next(e for e in events if e["event"] == "batch_written")
    return {
        "wall_s": round(wall, 2),
        "cpu_s": round(_children_cpu() - cpu0, 2),
        "first_operating_point_s": round(first["time"] - t0, 2),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def main():
    tmp = Path(tempfile.mkdtemp(prefix="jaxengine-repeat-"))
    env = {**os.environ, "JAXENGINE_CACHE_DIR": str(tmp / "cache")}
    for k in ("JAX_COMPILATION_CACHE_DIR", "JAXENGINE_NO_CACHE", "JAXENGINE_NO_PROGRAM_CACHE"):
        env.pop(k, None)
    args = [*ARGS, "--out", str(tmp / "run.h5")]
    timings = tmp / "timings.jsonl"
    out = {
        "question": "seconds from starting a repeat jaxengine simulate to its first point",
        "command": "jaxengine " + " ".join(ARGS) + " --out run.h5",
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
    }
    cpu0 = _children_cpu()
    t0 = time.time()
    subprocess.run([sys.executable, "-c", "import jaxengine.cli"], env=env, check=True)
    out["import_jaxengine_cli"] = {
        "wall_s": round(time.time() - t0, 2),
        "cpu_s": round(_children_cpu() - cpu0, 2),
    }
    out["cold"] = run_cli(args, env, timings)
    print("cold", out["cold"], flush=True)
    out["warm"] = run_cli(args, env, timings)
    print("warm", out["warm"], flush=True)
    # Without the stored program the jitted batch is another executable: its first run fills the
    # cache, the second is the state before programs were kept.
    plain = {**env, "JAXENGINE_NO_PROGRAM_CACHE": "1"}
    out["cold_without_stored_program"] = run_cli(args, plain, timings)
    out["warm_without_stored_program"] = run_cli(args, plain, timings)
    print("warm, program traced again", out["warm_without_stored_program"], flush=True)
    out["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    out["targets"] = {"warm_first_operating_point_s_under": 5.0}
    out["note"] = (
        "a load average above the CPU count means other work ran alongside: the wall seconds "
        "then exceed the CPU seconds"
    )
    print(json.dumps(out, indent=2))
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "simulate_repeat_start.json").write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
