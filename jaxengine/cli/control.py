"""`jaxengine control`: closed-loop spark control on MFB50, the run written per cycle.

Output HDF5 (per recorded cycle and cylinder [C, n_cyl] unless noted):

| name | what |
|---|---|
| `mfb50_true`, `mfb50_est`, `mfb50_target` | deg after TDC: true burn, sensor, set-point |
| `spark_advance_deg` | the spark each event ran with (deg before TDC) |
| `imep_pa`, `indicated_efficiency` | Pa; gross work over the fuel's heating value |
| `estimate_valid`, `saturated`, `misfire` | uint8 flags |
| `ops/<field>` | [C] the schedule (speed, manifold, mixture) and `burn_rate_factor` |
| `spark_map/*` | the feed-forward map used |

!!! example
    ```bash
    jaxengine control --engine dmb-i4 --sensor ideal --speed 2000 --intake-pressure 0.4:0.9 \\
        --cycles 40 --target-mfb50 8 --out loop.h5 --plot loop.png
    ```
"""

import json
import tomllib
from pathlib import Path

import typer

from jaxengine.cli.common import CliError, one_line_errors
from jaxengine.cli.output import check_outputs


RAMPED = {
    "speed_rpm": "--speed",
    "intake_pressure_bar": "--intake-pressure",
    "intake_temperature_k": "--intake-temperature",
    "afr": "--afr",
    "burn_rate_factor": "--burn-rate",
}


def control(
    engine: str = typer.Option("dmb-i4", "--engine", help="A preset name or a spec .toml."),
    sensor: str = typer.Option(
        "ideal",
        "--sensor",
        help="ideal (the true MFB50) | pressure (R&W on cylinder pressure) | FILE.eqx "
        "(an in-loop MFB50 sensor, estimators.save_loop_mfb50).",
    ),
    open_loop: bool = typer.Option(False, "--open-loop", help="The spark map alone, no loop."),
    speed: str = typer.Option("2000", "--speed", help="rev/min; a:b ramps over the cycles."),
    intake_pressure: str = typer.Option("0.6", "--intake-pressure", help="bar abs; a:b ramps."),
    intake_temperature: str = typer.Option("308", "--intake-temperature", help="K; a:b."),
    afr: str = typer.Option("14.7", "--afr", help="Air-fuel ratio (injector drift); a:b."),
    burn_rate: str = typer.Option(
        "1", "--burn-rate", help="Burn-speed factor (> 1 faster, e.g. an ethanol blend); a:b."
    ),
    cycles: int = typer.Option(300, "--cycles", min=2, help="Recorded cycles."),
    schedule: Path | None = typer.Option(
        None, "--schedule", help="A transient .toml ([[segment]] cycles = N, field = v or [a, b])."
    ),
    target_mfb50: float = typer.Option(8.0, "--target-mfb50", help="deg after firing TDC."),
    kp: float = typer.Option(0.05, "--kp", help="Proportional gain (deg spark / deg MFB50)."),
    ki: float = typer.Option(0.18, "--ki", help="Integral gain per cycle."),
    filter_constant: float = typer.Option(1.0, "--filter", help="Estimate filter weight (0..1]."),
    average_cycles: int = typer.Option(1, "--average", min=1, help="Moving average (paper: 14)."),
    spark_map: Path | None = typer.Option(
        None,
        "--spark-map",
        help="A .toml with speed_rpm, intake_pressure_bar, spark_deg; "
        "default: calibrated on the run's speed and pressure range (MFB50 at the target).",
    ),
    step: float = typer.Option(1.0, "--step", help="Integration step (crank deg)."),
    seed: int = typer.Option(0, "--seed", help="Random seed (cycle-to-cycle variation)."),
    out: Path = typer.Option(..., "--out", help="Output HDF5 file (loop.h5)."),
    plot: Path | None = typer.Option(None, "--plot", help="A PNG of MFB50, spark and IMEP."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing outputs."),
):
    """Run the engine with a spark controller on MFB50, cycle by cycle.

    Example: `jaxengine control --engine dmb-i4 --sensor ideal --speed 2000 --intake-pressure
    0.4:0.9 --cycles 300 --target-mfb50 8 --out loop.h5` (`--open-loop` for the map alone,
    `--sensor pressure` for the cylinder-pressure reference).
    """
    with one_line_errors(KeyError):
        values = {
            "speed_rpm": speed,
            "intake_pressure_bar": intake_pressure,
            "intake_temperature_k": intake_temperature,
            "afr": afr,
            "burn_rate_factor": burn_rate,
        }
        _control(locals(), values)


def ramp(flag: str, text: str, n: int):
    """`"0.4:0.9"` -> n values from 0.4 to 0.9; `"2000"` -> n times 2000."""
    import numpy as np

    parts = text.split(":")
    try:
        ends = [float(p) for p in parts]
    except ValueError:
        raise CliError(f"{flag} {text!r}: give a number or a ramp a:b such as 0.4:0.9") from None
    if len(ends) not in (1, 2):
        raise CliError(f"{flag} {text!r}: at most one ':' (a:b is a linear ramp)")
    return np.linspace(ends[0], ends[-1], n)


def schedule_file(path: Path):
    """Per-field arrays from a transient TOML of `[[segment]]` tables."""
    import numpy as np

    if not path.exists():
        raise CliError(f"--schedule {path}: no such file")
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise CliError(f"--schedule {path}: not valid TOML ({e})") from None
    segments = doc.get("segment")
    if not isinstance(segments, list) or not segments:
        raise CliError(f"--schedule {path}: needs [[segment]] tables with cycles = N")
    fields = {k: [] for k in RAMPED}
    last = {
        "speed_rpm": 2000.0,
        "intake_pressure_bar": 0.6,
        "intake_temperature_k": 308.0,
        "afr": 14.7,
        "burn_rate_factor": 1.0,
    }
    for i, seg in enumerate(segments):
        unknown = set(seg) - set(RAMPED) - {"cycles"}
        if unknown:
            raise CliError(
                f"--schedule {path}: segment {i + 1} has unknown keys {sorted(unknown)}; "
                f"use cycles and {', '.join(RAMPED)}"
            )
        n = seg.get("cycles")
        if not isinstance(n, int) or n < 1:
            raise CliError(f"--schedule {path}: segment {i + 1} needs cycles = a positive integer")
        for k in RAMPED:
            v = seg.get(k, last[k])
            a, b = (v if isinstance(v, list) else [v, v])[:2] if v is not None else (last[k],) * 2
            fields[k].append(np.linspace(float(a), float(b), n))
            last[k] = float(b)
    return {k: np.concatenate(v) for k, v in fields.items()}


def _control(args, values):
    import numpy as np

    out, plot, cycles = args["out"], args["plot"], int(args["cycles"])
    check_outputs(args["overwrite"], out=out, plot=plot)
    import jax
    import jax.numpy as jnp

    import jaxengine as je
    from jaxengine.cli.progress import working

    spec = (
        je.presets.get(args["engine"])
        if not args["engine"].endswith(".toml")
        else (je.spec_from_toml(Path(args["engine"]).read_text()))
    )
    if args["schedule"] is not None:
        prof = schedule_file(Path(args["schedule"]))
        cycles = int(prof["speed_rpm"].size)
    else:
        prof = {k: ramp(RAMPED[k], values[k], cycles) for k in RAMPED}
    if spec.combustion.kind != "si":
        raise CliError(
            f"--engine {args['engine']}: a compression-ignition engine has no spark to control; "
            "give a spark-ignition engine (dmb-i4, si-1cyl)"
        )
    observe = _sensor(args["sensor"], spec, args["step"])
    sched = je.OperatingPoint(
        **{k: jnp.asarray(v) for k, v in prof.items() if k != "burn_rate_factor"}
    )
    sched = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (cycles,)), sched)
    if args["spark_map"] is not None:
        smap = _read_map(Path(args["spark_map"]))
    else:
        grid = lambda x: np.unique([x.min(), x.max()])
        with working("calibrate the spark map"):
            smap = je.control.calibrate_spark_map(
                spec,
                grid(prof["speed_rpm"]),
                grid(prof["intake_pressure_bar"]),
                target_mfb50_deg=args["target_mfb50"],
                key=jax.random.key(args["seed"] + 1),
                n_cycles=8,
                step_deg=args["step"],
            )
    ctrl = (
        je.control.OpenLoopMap(smap, target_mfb50_deg=args["target_mfb50"])
        if args["open_loop"]
        else je.control.MFB50PI(
            smap,
            kp=args["kp"],
            ki=args["ki"],
            target_mfb50_deg=args["target_mfb50"],
            filter_constant=args["filter_constant"],
            average_cycles=args["average_cycles"],
        )
    )
    first = jax.tree_util.tree_map(lambda x: x[0], sched)
    with working(f"closed loop, {cycles} cycles"):
        loop = je.simulate_closed_loop(
            spec,
            first,
            ctrl,
            n_cycles=cycles,
            key=jax.random.key(args["seed"]),
            schedule=sched,
            observe=observe,
            burn_rate_factor=prof["burn_rate_factor"],
            step_deg=args["step"],
        )
        loop = jax.device_get(loop)
    _write(out, loop, prof, smap, args)
    s = je.control.loop_scores(loop, settle_from=min(cycles // 3, 30))
    code = int(loop.result)
    message = je.control.LOOP_MESSAGES.get(code, je.RESULT_MESSAGES.get(code, ""))
    typer.echo(
        f"{out}: {cycles} cycles; MFB50 RMS to target {s['mfb50_rms_deg']:.2f} deg per cycle, "
        f"{s['mfb50_mean_rms_deg']:.2f} deg as a 14-cycle mean; spark activity "
        f"{s['spark_activity_deg']:.2f} deg/cycle; efficiency {100 * s['efficiency']:.2f} %; "
        f"result {code}{' (' + message + ')' if code else ''}"
    )
    if plot is not None:
        _plot(plot, loop)


def _sensor(name, spec, step):
    import jaxengine as je

    if name == "ideal":
        return je.control.ideal_sensor(spec)
    if name == "pressure":
        return je.control.pressure_sensor(spec)
    path = Path(name)
    if path.suffix != ".eqx":
        raise CliError(f"--sensor {name!r}: use ideal, pressure or an in-loop sensor .eqx file")
    if not path.exists():
        raise CliError(f"--sensor {path}: no such file")
    from estimators.mfb50.loop_sensor import load_loop_mfb50

    return load_loop_mfb50(path, spec, step_deg=step)


def _read_map(path: Path):
    import jax.numpy as jnp

    import jaxengine as je

    if not path.exists():
        raise CliError(f"--spark-map {path}: no such file")
    doc = tomllib.loads(path.read_text())
    try:
        s, p, a = (
            jnp.asarray(doc[k], float) for k in ("speed_rpm", "intake_pressure_bar", "spark_deg")
        )
    except KeyError as e:
        raise CliError(
            f"--spark-map {path}: missing {e}; needs speed_rpm, intake_pressure_bar, "
            "spark_deg [n_speed][n_pressure]"
        ) from None
    if a.shape != (s.size, p.size):
        raise CliError(f"--spark-map {path}: spark_deg is {a.shape}, expected {(s.size, p.size)}")
    return je.control.SparkMap(s, p, a)


def _write(out, loop, prof, smap, args):
    import h5py
    import numpy as np

    tmp = Path(str(out) + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "jaxengine-closed-loop"
        f.attrs["options"] = json.dumps({k: str(v) for k, v in args.items()})
        f.attrs["result"] = int(loop.result)
        for name in (
            "mfb50_true",
            "mfb50_est",
            "mfb50_target",
            "spark_advance_deg",
            "imep_pa",
            "indicated_efficiency",
        ):
            f[name] = np.asarray(getattr(loop, name))
        for name in ("estimate_valid", "saturated"):
            f[name] = np.asarray(getattr(loop, name)).astype(np.uint8)
        f["misfire"] = np.asarray(loop.sim.misfire).astype(np.uint8)
        for k, v in prof.items():
            f[f"ops/{k}"] = np.asarray(v)
        f["spark_map/speed_rpm"] = np.asarray(smap.speed_rpm)
        f["spark_map/intake_pressure_bar"] = np.asarray(smap.intake_pressure_bar)
        f["spark_map/spark_deg"] = np.asarray(smap.spark_deg)
    tmp.replace(out)


def _plot(path, loop):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    import jaxengine as je

    k = np.arange(np.shape(loop.mfb50_true)[0])
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(k, np.asarray(loop.mfb50_true)[:, 0], ".", ms=3, label="true, cyl. 1")
    ax[0].plot(k, je.control.trailing_mean(loop.mfb50_true, 14)[:, 0], label="14-cycle mean")
    ax[0].plot(k, np.asarray(loop.mfb50_est)[:, 0], "x", ms=3, label="sensor")
    ax[0].plot(k, np.asarray(loop.mfb50_target)[:, 0], "k--", lw=0.8, label="target")
    ax[0].set_ylabel("MFB50 (deg aTDC)")
    ax[0].legend(fontsize=8, ncol=4)
    ax[1].plot(k, np.asarray(loop.spark_advance_deg))
    ax[1].set_ylabel("spark advance (deg), per cyl.")
    ax[2].plot(k, np.asarray(loop.imep_pa).mean(1) / 1e5)
    ax[2].set_ylabel("IMEP, cyl. mean (bar)")
    ax[2].set_xlabel("cycle")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
