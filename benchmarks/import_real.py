"""Importing the genset recordings: which import, which fail and why, how long it takes, and how
reproducible TDC, gain and IMEP are between repeats of one state, with each file's own TDC and
gain (`--shared-calibration none`) and with them pooled over a mounting (`per-folder`, the
default).

    python benchmarks/import_real.py        # -> benchmarks/results/import_real.json

Reads the 120 raw recordings of `tue-4gb10` (a single-cylinder SI genset: 60-2 wheel and
pressure-transducer voltages at 100 kHz, gain, offset and TDC unknown) where they are, with only
the engine geometry given, as `jaxengine import` does. A state is a folder and load (e.g.
NewE0 FULL; a motored record, e.g. a coast-down, is a state of its own); its repeats are the
files of that state. Wall times, on the machine the JSON names: a cold process with an empty
persistent XLA cache (all compilation), this process with that cache warm (what a second
`jaxengine import` costs: the CLI uses the same kind of cache), and a second import in the same
process.
"""

import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import jax
import numpy as np

import jaxengine.recording.pipeline
import jaxengine.recording.read
import jaxengine.recording.text
from jaxengine import analysis, sensors
from jaxengine.cli.compile_cache import enable_compile_cache
from jaxengine.recording import ImportOptions, engine_for_recording, import_recordings


ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "real-data" / "tue-4gb10"
OUT = ROOT / "benchmarks" / "results" / "import_real.json"


def state_of(path: Path) -> str:
    """Folder and load of a recording, from its (typo-ridden) name."""
    name = path.name.lower()
    load = "other"
    for key, words in (
        ("full", ("full", "_fl")),
        ("half", ("half", "_hl")),
        ("no", ("no_load", "n0_load", "-no-", "_nl", "no-")),
        ("motored", ("choke", "no_fuel")),
    ):
        if any(w in name for w in words):
            load = key
            break
    return f"{path.parent.relative_to(DATA)} {load}"


SPEC_MM = dict(cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5)


def _import(scope: str):
    spec = engine_for_recording(**SPEC_MM)
    files = sorted(DATA.rglob("*.gz"))
    t0 = time.perf_counter()
    done, errors = import_recordings(files, spec, ImportOptions(shared_calibration=scope))
    return files, done, errors, time.perf_counter() - t0


# (module, function, stage): what the per-stage profile times; each call waits for its result, so
# an asynchronous XLA program is counted in the stage that launched it
_STAGES = (
    (jaxengine.recording.text, "read_bytes", "read: decompress"),
    (jaxengine.recording.read, "read_text", "read: text parse"),
    (jaxengine.recording.pipeline, "read_recording", "read: channels, checks, classify"),
    (sensors, "decode_wheel_signal", "wheel: edges and decode"),
    (sensors, "learn_pitch_errors", "wheel: pitch errors (eigh)"),
    (sensors, "decode_wheel", "wheel: decode with pitch errors"),
    (sensors, "stroke_phase_from_pressure", "stroke phase"),
    (jaxengine.recording.pipeline, "looks_motored", "motored or fired"),
    (sensors, "resample_to_angle", "resample to crank angle"),
    (analysis, "calibrate_transducer", "transducer calibration"),
    (analysis, "tdc_estimate", "TDC estimate (thermodynamic)"),
    (analysis, "peak_pressure", "peak pressure, IMEP"),
    (analysis, "imep", "peak pressure, IMEP"),
)


def _stage_profile(every: int = 6) -> dict:
    """Seconds per stage (exclusive of the stages inside it) of a repeat import in this process
    of every `every`-th file, the rest under "other" (batch logic, sharing, checks)."""
    spec = engine_for_recording(**SPEC_MM)
    files = sorted(DATA.rglob("*.gz"))[::every]
    spent: dict[str, float] = defaultdict(float)
    inner: list[float] = []

    def timed(fun, stage):
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            inner.append(0.0)
            try:
                return jax.block_until_ready(fun(*args, **kwargs))
            finally:
                dt = time.perf_counter() - t0
                spent[stage] += dt - inner.pop()
                if inner:
                    inner[-1] += dt

        return call

    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in _STAGES]
    import_recordings(files, spec, ImportOptions())  # compiled, in memory
    for mod, name, stage in _STAGES:
        setattr(mod, name, timed(getattr(mod, name), stage))
    try:
        t0 = time.perf_counter()
        import_recordings(files, spec, ImportOptions())
        total = time.perf_counter() - t0
    finally:
        for mod, name, fun in saved:
            setattr(mod, name, fun)
    stages = dict(sorted(spent.items(), key=lambda kv: -kv[1]))
    stages["other"] = total - sum(spent.values())
    return {
        "files": len(files),
        "wall_s": total,
        "stage_s": stages,
        "stage_s_per_file": {k: v / len(files) for k, v in stages.items()},
    }


def _timed_process(cache: str) -> float:
    """Wall time (s) of the import in a new process using the XLA cache folder `cache`."""
    env = dict(os.environ, JAXENGINE_CACHE_DIR=cache)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    out = subprocess.run(
        [sys.executable, __file__, "--time-only"], env=env, capture_output=True, text=True
    )
    if out.returncode:
        raise SystemExit(out.stderr)
    return float(out.stdout.strip().splitlines()[-1])


def _row(r) -> dict:
    path = Path(r.info["file"])
    valid = np.asarray(r.result.cycle_valid)
    imep = float(np.mean(np.asarray(r.result.imep_pa)[valid, 0]))
    cov = float(np.std(np.asarray(r.result.imep_pa)[valid, 0]) / abs(imep))
    cal, info = r.calibration, r.info
    return {
        "file": str(path.relative_to(DATA)),
        "state": state_of(path) + (" motored" if info["motored"] else ""),
        "cycles": int(valid.sum()),
        "rpm": float(np.nanmean(r.result.mean_speed_rpm)),
        "motored": info["motored"],
        "tdc_method": info["tdc_method"],
        "tdc_from": info["tdc_from"],
        "tdc_wheel_deg": float(cal.tdc_angle_deg),
        "tdc_std_deg": float(cal.tdc_angle_std_deg),
        "tdc_own_deg": float(info.get("tdc_own_deg", cal.tdc_angle_deg)),
        "gain_bar_per_v": float(cal.pressure_gain_pa_per_v) / 1e5,
        "gain_std_bar_per_v": float(cal.pressure_gain_std_pa_per_v) / 1e5,
        "gain_own_bar_per_v": float(info.get("gain_own_pa_per_v", cal.pressure_gain_pa_per_v))
        / 1e5,
        "gain_shared_by": int(info.get("gain_shared_by", 1)),
        "imep_bar": imep / 1e5,
        "cov_imep_within_record": cov,
        "pmax_bar": float(np.mean(np.asarray(r.result.pmax_pa)[valid, 0])) / 1e5,
    }


def _states(rows: list[dict]) -> dict:
    per_state = defaultdict(list)
    for row in rows:
        per_state[row["state"]].append(row)
    states = {}
    for state, rs in sorted(per_state.items()):
        if len(rs) < 2:
            continue
        imeps = np.array([x["imep_bar"] for x in rs])
        tdcs = np.array([x["tdc_wheel_deg"] for x in rs])
        own = np.array([x["tdc_own_deg"] for x in rs])
        gains = np.array([x["gain_bar_per_v"] for x in rs])
        states[state] = {
            "repeats": len(rs),
            "tdc_wheel_deg_mean": float(np.mean(tdcs)),
            "tdc_wheel_deg_std_between_repeats": float(np.std(tdcs, ddof=1)),
            "tdc_own_deg_std_between_repeats": float(np.std(own, ddof=1)),
            "tdc_std_deg_mean": float(np.mean([x["tdc_std_deg"] for x in rs])),
            "gain_cov_between_repeats": float(np.std(gains, ddof=1) / np.mean(gains)),
            "imep_bar_mean": float(np.mean(imeps)),
            "imep_cov_between_repeats": float(np.std(imeps, ddof=1) / abs(np.mean(imeps))),
        }
    return states


def main() -> None:
    if not DATA.is_dir():
        raise SystemExit(f"the genset recordings are not at {DATA}")
    if "--time-only" in sys.argv:
        enable_compile_cache()
        print(_import("per-folder")[3])
        return
    cache = tempfile.mkdtemp(prefix="import-real-xla-")
    cold = _timed_process(cache)  # a new process, empty cache: compiles everything, fills it
    os.environ["JAXENGINE_CACHE_DIR"] = cache
    enable_compile_cache()
    files, done, errors, cached = _import("per-folder")  # this process: the warm cache
    _, _, _, warm = _import("per-folder")  # again: compiled programs in memory
    _, own_done, own_errors, _ = _import("none")
    profile = _stage_profile()
    shutil.rmtree(cache, ignore_errors=True)
    rows = [_row(r) for r in done]
    own_rows = [_row(r) for r in own_done]
    lines = [e.message.replace(str(DATA) + "/", "") for e in errors]
    own_lines = [e.message.replace(str(DATA) + "/", "") for e in own_errors]
    methods = defaultdict(int)
    for r in rows:
        methods[r["tdc_method"]] += 1
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_1min": os.getloadavg()[0],
        "engine": "genset, 67 x 55 mm, conrod 84 mm, CR 8.5 (given); nothing else given",
        "files": len(files),
        "imported": len(done),
        "errors": len(errors),
        "wall_s": cold,
        "wall_s_cache_warm_process": cached,
        "wall_s_warm_in_process": warm,
        "wall_s_per_file": cold / len(files),
        "stage_profile": profile,
        "stage_s": profile["stage_s"],
        "tdc_methods": dict(methods),
        "error_lines": lines,
        "error_lines_same_without_sharing": lines == own_lines,
        "error_kinds": _kinds(errors),
        "states": _states(rows),
        "states_own_calibration": _states(own_rows),
        "records": rows,
    }
    OUT.write_text(json.dumps(res, indent=2))
    print(json.dumps({k: v for k, v in res.items() if k != "records"}, indent=1))


def _kinds(errors) -> dict[str, int]:
    kinds = defaultdict(int)
    for e in errors:
        text = re.sub(r"^.*?: ", "", e.message, count=1)
        text = re.sub(r"[\d.]+", "#", text)[:70]
        kinds[text] += 1
    return dict(sorted(kinds.items(), key=lambda kv: -kv[1]))


if __name__ == "__main__":
    main()
