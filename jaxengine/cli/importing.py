"""`jaxengine import`: raw bench recordings to one calibrated record dataset.

!!! example
    ```bash
    jaxengine import bench/*.txt.gz --out rec.h5 --cylinders 1 --bore-mm 67 --stroke-mm 55 \
        --conrod-mm 84 --compression-ratio 8.5
    jaxengine import run.csv --columns time,wheel,pressure --wheel 60-2 --engine dmb-i4 --out rec.h5
    jaxengine import motored.txt fired.txt --columns angle,pressure* --speed-rpm 1800 \
        --cylinders 1 --bore-mm 86 --stroke-mm 75 --conrod-mm 118 --compression-ratio 21.2 \
        --out rec.h5
    ```

Angle-domain files (pressure per crank-angle step, a column with role `angle`, or a first column
that repeats a ramp) go through `jaxengine.recording.angle_batch`.
"""

from pathlib import Path

import typer

from jaxengine.cli.common import CliError, fail, one_line_errors, plural


def import_files(
    files: list[Path] = typer.Argument(
        ..., help="Recordings: delimited text (.gz/.bz2/.xz too), .xlsx, .mf4, .mat, .tdms, .h5."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="The record dataset to write (.h5)."),
    columns: str | None = typer.Option(
        None,
        "--columns",
        help="The files' columns in order, e.g. time,wheel,pressure ('-' skips one); "
        "default: classified from the signals (printed).",
    ),
    channel_map: Path | None = typer.Option(
        None, "--channel-map", help="TOML channel map: per channel its column, role, unit, gain."
    ),
    rate_hz: float | None = typer.Option(
        None, "--rate-hz", help="Sample rate (Hz): builds the time axis, or checks the file's."
    ),
    wheel: str = typer.Option("60-2", "--wheel", help="Toothed-wheel pattern, e.g. 60-2, 36-1."),
    encoder: int | None = typer.Option(
        None, "--encoder", help="An N-line encoder instead of a gap wheel (lines per revolution)."
    ),
    index: bool = typer.Option(
        False, "--index", help="The encoder has an index (once-per-revolution) channel."
    ),
    engine: str | None = typer.Option(
        None, "--engine", help="Preset name or spec TOML (default: by --cylinders)."
    ),
    cylinders: int | None = typer.Option(None, "--cylinders", help="Number of cylinders."),
    bore_mm: float | None = typer.Option(None, "--bore-mm", help="Bore (mm)."),
    stroke_mm: float | None = typer.Option(None, "--stroke-mm", help="Stroke (mm)."),
    conrod_mm: float | None = typer.Option(None, "--conrod-mm", help="Conrod length (mm)."),
    compression_ratio: float | None = typer.Option(
        None, "--compression-ratio", help="Compression ratio (-)."
    ),
    step_deg: float | None = typer.Option(
        None, "--step-deg", help="Crank-angle grid step (deg; default 0.5, an angle file's own)."
    ),
    tdc_deg: float | None = typer.Option(
        None,
        "--tdc-deg",
        help="Wheel angle of firing TDC after tooth 0 (deg), when known; default: from the "
        "motored recordings given, else per recording.",
    ),
    motored: bool | None = typer.Option(
        None,
        "--motored/--fired",
        help="Say the recordings are motored (no combustion) or fired; default: told from the "
        "pressure.",
    ),
    shared_calibration: str = typer.Option(
        "per-folder",
        "--shared-calibration",
        help="Which recordings share one TDC angle and one transducer gain, pooled over them: "
        "per-folder (one folder, the same channels: one mounting), all, or none (each its own; "
        "a motored TDC is still given to the fired records it fits). Each file's own estimates "
        "stay in meta['records'].",
    ),
    angle_zero_deg: float | None = typer.Option(
        None,
        "--angle-zero-deg",
        help="Angle-domain files (--columns angle,pressure): the file angle of firing TDC; "
        "default: found from the pressure (motored files first).",
    ),
    speed_rpm: float | None = typer.Option(
        None, "--speed-rpm", help="Angle-domain files: the engine speed (rpm), the file has none."
    ),
    absolute: bool | None = typer.Option(
        None,
        "--absolute/--relative",
        help="Angle-domain files: the pressure is absolute, or to be pegged on its compression; "
        "default: absolute unless its levels say otherwise.",
    ),
    skip_broken: bool = typer.Option(
        False,
        "--skip-broken",
        help="Write the recordings that import and report the broken ones (default: write "
        "nothing when any file is broken).",
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out file."),
):
    """Import raw recordings (time, wheel or encoder voltage, pressure-transducer voltage) into one
    dataset of calibrated cycles: edges, decoding, 4-stroke phase, TDC, transducer gain and offset.

    Prints one line per file (cycles, mean rpm, TDC angle, gain, quality) and one `error:` line
    per broken file, naming the file and the channel. Angle-domain files (`--columns
    angle,pressure`: pressure per crank-angle step, e.g. IndiCom or KiBox exports) are read as
    cycles on their angle; TDC is found on it (or `--angle-zero-deg`), the speed is `--speed-rpm`.

    Example: `jaxengine import bench/*.txt.gz --out rec.h5 --cylinders 1 --bore-mm 67
    --stroke-mm 55 --conrod-mm 84 --compression-ratio 8.5`
    """
    from jaxengine.cli.output import check_output
    from jaxengine.cli.progress import progress_bar

    with one_line_errors():
        check_output(out, overwrite)
        from jaxengine import io as jio
        from jaxengine.recording import (
            ImportOptions,
            engine_for_recording,
            import_recordings,
            records_dataset,
        )
        from jaxengine.recording.shared_calibration import SCOPES

        if shared_calibration not in SCOPES:
            raise CliError(
                f"--shared-calibration {shared_calibration!r}: use one of {', '.join(SCOPES)}"
            )
        spec = engine_for_recording(
            engine,
            cylinders=cylinders,
            bore_mm=bore_mm,
            stroke_mm=stroke_mm,
            conrod_mm=conrod_mm,
            compression_ratio=compression_ratio,
        )
        from jaxengine.recording.angle_axis import is_angle_domain

        cmap = None if channel_map is None else str(channel_map)
        angle = bool(files) and is_angle_domain(files[0], columns=columns, channel_map=cmap)
        if angle:
            done, errors, summary = _import_angle(
                files, spec, columns, cmap, angle_zero_deg, speed_rpm, absolute, step_deg, motored
            )
        options = ImportOptions(
            columns=columns,
            channel_map=None if channel_map is None else str(channel_map),
            rate_hz=rate_hz,
            wheel=wheel,
            encoder_lines=encoder,
            index=index,
            step_deg=0.5 if step_deg is None else step_deg,
            tdc_angle_deg=tdc_deg,
            motored=motored,
            shared_calibration=shared_calibration,
        )
        if not angle:
            with progress_bar("importing", total=2 * len(files), unit="step", what="steps") as bar:
                done, errors = import_recordings(files, spec, options, progress=bar)
            summary = type(done[0]).summary_line if done else str
        for rec in done:
            for note in rec.notes:
                typer.echo(f"note: {rec.info['name']}: {note}", err=True)
            typer.echo(summary(rec))
        for e in errors:
            typer.echo(f"error: {e.message}", err=True)
        if errors and not skip_broken:
            fail(
                f"{plural(len(errors), 'broken recording')} of {len(files)}: nothing written "
                "(fix or leave them out, or pass --skip-broken)"
            )
        if not done:
            raise CliError("no recording imported: nothing written")
        jio.save(out, records_dataset(done, spec), overwrite=overwrite)
    typer.echo(f"wrote {out}: {plural(len(done), 'recording')}", err=True)


def _import_angle(files, spec, columns, cmap, zero, rpm, absolute, step, motored):
    """(imported, errors, summary line) of angle-domain files (`recording.angle_import`)."""
    from jaxengine.recording.angle_batch import angle_summary_line, import_angle_recordings
    from jaxengine.recording.angle_import import AngleOptions

    options = AngleOptions(
        columns=columns,
        channel_map=cmap,
        angle_zero_deg=zero,
        speed_rpm=rpm,
        absolute=absolute,
        step_deg=step,
        motored=motored,
    )
    done, errors = import_angle_recordings(files, spec, options)
    return done, errors, angle_summary_line
