"""`jaxengine simulate`: an operating map in batches into a dataset file, with a progress bar.

!!! example
    ```bash
    jaxengine simulate --out demo.h5                       # the demo map, its summary and demo.png
    jaxengine simulate --engine si-1cyl --speed 1500,2500 --intake-pressure 0.6,0.9 --out run.h5
    jaxengine simulate --map design.toml --out run.mf4      # a map file, written as ASAM MDF4
    jaxengine simulate --map design.toml --out run.zarr --ray local   # Ray tasks, one Zarr store
    ```
"""

import functools
import sys
from pathlib import Path

import typer

from jaxengine.cli.common import CliError, fail, plural
from jaxengine.cli.output import check_output
from jaxengine.cli.simulate_plan import build_ops, flag_name, solve_targets


__all__ = ["flag_name", "simulate"]

DEMO_CYCLES = 20
DEFAULT_CYCLES = 50


def simulate(
    out: Path = typer.Option(
        ...,
        "--out",
        "-o",
        help="Output file: .h5 (HDF5, default), .zarr (Zarr v3 store), .mf4 (ASAM MDF4) or .mat.",
    ),
    engine: str = typer.Option(
        None, help="Engine preset: dmb-i4 (default), changfa-186f, si-1cyl."
    ),
    speed: str = typer.Option(
        None, help="speed_rpm: mean engine speed (rev/min). Comma lists form a grid."
    ),
    intake_pressure: str = typer.Option(
        None, help="intake_pressure_bar: intake manifold pressure (bar abs)."
    ),
    intake_temperature: str = typer.Option(
        None, help="intake_temperature_k: intake manifold temperature (K)."
    ),
    exhaust_pressure: str = typer.Option(
        None, help="exhaust_pressure_bar: exhaust back-pressure (bar abs)."
    ),
    spark_advance: str = typer.Option(
        None, help="spark_advance_deg: spark timing (deg before firing TDC)."
    ),
    afr: str = typer.Option(None, help="afr: air-fuel mass ratio."),
    fuel_mass: str = typer.Option(
        None, help="fuel_mass_mg: fuel per cylinder per cycle (mg), compression ignition."
    ),
    injection_advance: str = typer.Option(
        None, help="injection_advance_deg: start of injection (deg before TDC)."
    ),
    vis: str = typer.Option(None, help="vis: variable-intake-system switch, 0 or 1."),
    misfire_rate: str = typer.Option(
        None, help="misfire_rate: probability a cylinder misfires in a cycle (0..1)."
    ),
    cycles: int = typer.Option(
        None,
        min=1,
        help=f"Recorded cycles per operating point (default {DEFAULT_CYCLES}; demo {DEMO_CYCLES}).",
    ),
    seed: int = typer.Option(
        None, min=0, help="Seed; operating point i draws from fold_in(key(seed), i) (default 0)."
    ),
    batch_size: int = typer.Option(
        None,
        min=1,
        help="Operating points per batch, durable after each (default: 12,800 cycles' worth, "
        "16 to 256 per device; the next batch computes while one is written).",
    ),
    map_file: Path = typer.Option(
        None,
        "--map",
        help="Map file (TOML): grid, lhs, points, target (docs: guide/simulate, map files).",
    ),
    format: str = typer.Option(
        None, "--format", help="h5, mdf or mat (default: from the --out extension)."
    ),
    step: float = typer.Option(
        None,
        min=0.01,
        max=10.0,
        help="step_deg: integration step (crank deg). Default: per point by speed, the largest "
        "the convergence check supports: 1 from 2000 rpm, 0.5 below (never coarser than the "
        "output step; docs: guide/simulate, integration step).",
    ),
    output_step: float = typer.Option(
        None, min=0.01, max=10.0, help="output_step_deg: stored sample step (crank deg, default 1)."
    ),
    warmup_cycles: int = typer.Option(
        None, min=0, help="Unrecorded cycles before the record (default 3)."
    ),
    fields: str = typer.Option(
        None, help="Result fields to store, comma list such as pressure,imep_pa (default all)."
    ),
    sensors: bool = typer.Option(
        True, "--sensors/--no-sensors", help="Record the 60-2 wheel's tooth times (1 MHz timer)."
    ),
    plot: bool = typer.Option(
        None,
        "--plot/--no-plot",
        help="Write <out>.png of operating point 0 (default: on for the demo only).",
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out file."),
    resume: bool = typer.Option(
        False, "--resume", help="Finish an interrupted run of the same command."
    ),
    ray: str = typer.Option(
        None,
        "--ray",
        help="Run the batches as Ray tasks: 'local' (a cluster of this machine's cores), the "
        "head's host:port, ray://host:port or 'auto'; results are written here (docs: "
        "guide/cluster).",
    ),
):
    """Simulate an operating map in batches into a dataset file, with a progress bar.

    With no operating-point flags and no --map it runs a small built-in map on dmb-i4 (the demo),
    prints the summary and writes <out>.png.

    Example: `jaxengine simulate --engine si-1cyl --speed 1500,2500 --cycles 5 --out run.h5`
    """
    flags = {
        "speed_rpm": speed,
        "intake_pressure_bar": intake_pressure,
        "intake_temperature_k": intake_temperature,
        "exhaust_pressure_bar": exhaust_pressure,
        "spark_advance_deg": spark_advance,
        "afr": afr,
        "fuel_mass_mg": fuel_mass,
        "injection_advance_deg": injection_advance,
        "vis": vis,
        "misfire_rate": misfire_rate,
    }
    try:
        _simulate(
            out=out,
            engine=engine,
            flags=flags,
            cycles=cycles,
            seed=seed,
            batch_size=batch_size,
            map_file=map_file,
            format=format,
            step=step,
            output_step=output_step,
            warmup_cycles=warmup_cycles,
            fields=fields,
            sensors=sensors,
            plot=plot,
            overwrite=overwrite,
            resume=resume,
            ray=ray,
        )
    except (CliError, ValueError, OSError) as e:  # DatasetError is a ValueError
        fail(str(e))


def _simulate(
    *,
    out,
    engine,
    flags,
    cycles,
    seed,
    batch_size,
    map_file,
    format,
    step,
    output_step,
    warmup_cycles,
    fields,
    sensors,
    plot,
    overwrite,
    resume,
    ray=None,
):
    from jaxengine import io as jio

    out = Path(out)
    fmt = jio.format_of(str(out), format)
    if overwrite and resume:
        raise CliError("--overwrite and --resume contradict each other; give one")
    # Every output is checked before the map is read or anything compiles.
    store = out if fmt in ("h5", "zarr") else out.with_name(out.name + ".partial.h5")
    png = out.with_suffix(".png")
    from jaxengine.cli.simulate_ray import check_store_out

    # A Zarr store is a folder: ours to resume or replace, anything else refused.
    (check_store_out if fmt == "zarr" else check_output)(out, overwrite=True)
    if out.exists() and not (overwrite or resume):
        raise CliError(
            f"{out}: already exists; pass --overwrite to replace it or --resume to finish it"
        )
    ops, mapped, demo = build_ops(flags, map_file)
    plot = demo if plot is None else plot
    if plot:
        check_output(png, overwrite, flag="the figure", resume=resume)
    if fmt not in ("h5", "zarr") and resume and out.exists():
        typer.echo(f"{out}: already complete; nothing to resume", err=True)
        return
    spec, engine = _engine(engine, mapped, map_file)
    n_cycles = cycles or (
        mapped.cycles if mapped and mapped.cycles else (DEMO_CYCLES if demo else DEFAULT_CYCLES)
    )
    seed = seed if seed is not None else (mapped.seed if mapped and mapped.seed is not None else 0)
    options = dict(mapped.options) if mapped else {}
    for k, v in (
        ("step_deg", step),
        ("output_step_deg", output_step),
        ("warmup_cycles", warmup_cycles),
    ):
        if v is not None:
            options[k] = v
    store_fields = _store_fields(fields)
    if overwrite:
        for p in (out, store):
            if p.exists():
                jio.remove_dataset(str(p))  # a folder that is not a jaxengine store is refused
    target = mapped.target if mapped else None
    if target:
        ops = solve_targets(spec, ops, target, seed, n_cycles, options)
    stored = dict(options)
    if "step_deg" not in options:  # the rule's name and bands: the file says how each point ran
        from jaxengine.maps import STEP_BANDS

        stored["step_deg"] = "by speed"
        stored["step_bands"] = [list(b) for b in STEP_BANDS]
    header = {
        "seed": seed,
        "n_cycles": n_cycles,
        "engine": engine,
        "options": {**stored, "sensors": bool(sensors), "fields": store_fields},
        "meta": {
            "command": " ".join(["jaxengine", *sys.argv[1:]]),
            "map": str(map_file or ""),
            "target": target or {},
        },
    }
    writer = jio.DatasetWriter(
        str(store), spec=spec, ops=ops, header=header, fields=store_fields, resume=resume
    )
    _run(
        spec,
        ops,
        writer,
        store,
        out,
        resume=resume,
        ray=ray,
        n_cycles=n_cycles,
        seed=seed,
        batch_size=batch_size,
        sensors=sensors,
        options=options,
    )
    if plot:
        from jaxengine.cli.info import draw

        draw(str(store), op=0, cycle=0, out=png)
        typer.echo(f"wrote {png}", err=True)
    if fmt not in ("h5", "zarr"):
        jio.save(str(out), jio.load(str(store)), format=fmt, overwrite=True)
        store.unlink()
    n_ops = writer.n_ops
    typer.echo(
        f"wrote {out} ({plural(n_ops, 'operating point')} x {plural(n_cycles, 'cycle')})",
        err=True,
    )


def _engine(engine, mapped, map_file):
    """`(spec, name)` of the --engine flag, else the map's `engine`, else dmb-i4."""
    import jaxengine as je

    names = je.presets.names()
    if engine is None and mapped is not None and mapped.engine:
        if mapped.engine not in names:
            raise CliError(
                f"--map {map_file}: engine = {mapped.engine!r} is not a preset; choose one of "
                + ", ".join(names)
            )
        engine = mapped.engine
    engine = engine or "dmb-i4"
    if engine not in names:
        raise CliError(f"--engine {engine!r} is not a preset; choose one of {', '.join(names)}")
    return je.presets.get(engine), engine


def _store_fields(fields):
    """The --fields list, each a result field (checked before any simulating: a typo must not
    cost a batch); None: all."""
    if fields is None:
        return None
    import dataclasses

    import jaxengine as je

    store_fields = [f.strip() for f in fields.split(",") if f.strip()]
    known = [f.name for f in dataclasses.fields(je.SimResult)]
    bad = [f for f in store_fields if f not in known]
    if bad:
        raise CliError(
            f"--fields: '{bad[0]}' is not a result field; choose from {', '.join(known)}"
        )
    return store_fields


def _run(
    spec, ops, writer, store, out, *, resume, n_cycles, seed, batch_size, sensors, options, ray=None
):
    """The pending batches under the bar, then the summary; ^C says how to resume."""
    from jaxengine import maps
    from jaxengine.cli.compile_cache import program_dir
    from jaxengine.cli.simulate_ray import print_store_summary, run_ray_batches
    from jaxengine.cli.simulate_run import print_summary, run_batches

    if ray is not None:
        run_batches = functools.partial(run_ray_batches, address=ray)

    n_ops = writer.n_ops
    pending = writer.pending()
    if resume and len(pending) < n_ops:
        typer.echo(
            f"resuming {store}: {n_ops - len(pending)} of {plural(n_ops, 'operating point')} "
            "already written",
            err=True,
        )
    try:
        run_batches(
            spec,
            ops,
            writer,
            pending,
            n_cycles=n_cycles,
            seed=seed,
            batch_size=batch_size,
            sensors=maps.DatasetSensors() if sensors else None,
            options=options,
            program_dir=program_dir(),
        )
    except KeyboardInterrupt:
        done = int(writer.done.sum())
        if writer.exists:
            msg = (
                f"interrupted: {done} of {plural(n_ops, 'operating point')} are in {store}; "
                "rerun the same command with --resume to finish"
            )
        else:  # the file appears with the first finished batch
            msg = (
                f"interrupted before the first batch finished: {store} was not written; "
                "rerun the command (a smaller --batch-size gives earlier checkpoints)"
            )
        typer.echo(msg, err=True)
        raise typer.Exit(130) from None
    (print_store_summary if writer.zarr else print_summary)(str(store), title=str(out))
