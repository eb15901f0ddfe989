"""`jaxengine predict tdnn`: a trained TDNN on imported real records and simulated datasets, written
per cycle on the crank-angle grid (`prediction_file`); record files of uniform-time signals (no
crank angle) are written in time.

!!! example
    ```bash
    jaxengine predict tdnn --model tdnn.eqx --data rec.h5 --data rec2.h5 --out pred.h5
    ```
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from jaxengine.cli.common import fail as _fail
from jaxengine.cli.output import check_output


def _load(model_path, path):
    """("measured", entries, layout) or ("simulated", dataset, layout) of one dataset file,
    checked against the layout the model was trained for."""
    import jaxengine as je
    from estimators.tdnn.model_file import read_header
    from jaxengine.cli.measured_data import load_measured
    from jaxengine.cli.tdnn_records import check_model_layout

    trained = read_header(model_path)[0].get("trained_for") or {}
    m = load_measured(path)
    if m is None:
        ds = je.io.load(path)
        item = ("simulated", ds, je.io.layout(ds))
    else:
        item = ("measured", m[1], m[2])
    check_model_layout(model_path, trained, item[2], data=str(path))
    return item


def _rows(model, model_path, path, item, cylinder, calibrated, reference):
    """The cycles (`tdnn_records`) of one loaded file; ValueError when unusable."""
    from jaxengine.cli.tdnn_records import measured_cycles, simulated_cycles

    kind, what, layout = item
    if kind == "simulated":
        if reference is not None:
            raise ValueError(
                f"--data {path}: the model {model_path} predicts the deviation from its "
                "training records' mean cycle; give imported records (`jaxengine import`)"
            )
        return simulated_cycles(model, what, path, cylinder)
    return measured_cycles(
        model,
        what,
        cylinder,
        calibrated=calibrated,
        pattern=layout.get("wheel") or "60-2",
        reference=reference,
    )


def predict_tdnn(
    model_path: Path = typer.Option(..., "--model", help="model file from `train tdnn`."),
    data: list[Path] = typer.Option(
        ...,
        "--data",
        help="data: imported records (`jaxengine import`), a dataset or a record file; repeat "
        "for several.",
    ),
    out: Path = typer.Option(..., "--out", help="HDF5 file of the prediction (see the CLI guide)."),
    cylinder: int = typer.Option(0, help="cylinder whose pressure is compared (0-based)."),
    uncalibrated: bool = typer.Option(
        False,
        "--uncalibrated",
        help="score records whose TDC or gain could not be calibrated against the transducer "
        "voltage (pressure_true and its labels in V) instead of refusing them.",
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing --out."),
    reference: list[Path] = typer.Option(
        None,
        "--reference",
        help="imported records of the test's operating point (repeatable): their mean cycle "
        "(B1) is what a model trained with --reference mean or map adds its deviation to.",
    ),
):
    """Predict cylinder pressure with a trained TDNN; write it beside the measured pressure.

    Datasets and imported records give one file on the crank-angle grid: `crank_angle_deg`,
    `pressure_true` / `pressure_pred` [n_cycles, n_angles] (Pa), per cycle `pmax_*`,
    `pmax_deg_*`, `imep_*`, `mfb50_*` (`_true`, `_pred`), `cycle_valid`, `invalid_reason` and
    `record`. Records whose TDC or gain was not calibrated are refused unless `--uncalibrated`.
    Record files (uniform time, no crank angle) give `pressure_true`, `pressure_pred` and
    `time_s` [n_records, n] and `r2`.

    A model trained with `--reference map` learnt each cycle's deviation from its operating
    point's mean cycle: `--reference design.h5` (records of the test's point) gives that cycle,
    and the summary line scores it alone beside the prediction (B1). With a `--reference mean`
    model, `--reference` replaces the training records' mean cycle.

    Example: `jaxengine predict tdnn --model tdnn.eqx --data test.h5 --out pred.h5`
    """
    from estimators.tdnn.model_file import check_trained_for, load_tdnn, read_header
    from jaxengine.cli.measured_data import check_calibrated
    from jaxengine.cli.prediction_file import write_prediction
    from jaxengine.cli.tdnn import is_record_file

    try:
        check_output(out, overwrite)
        for path in data:
            if not path.exists():
                raise ValueError(f"--data {path}: no such file.")
        model = load_tdnn(model_path)
        files = [p for p in data if is_record_file(p)]
        if files:
            if len(data) > 1:
                raise ValueError(
                    f"--data {files[0]}: a record file (uniform-time signals) has no crank angle "
                    "and is predicted alone; give it in its own `predict tdnn`"
                )
            check_trained_for(model_path, data[0])
            return _predict_in_time(model, model_path, data[0], out, cylinder)
        meta = read_header(model_path)[0].get("meta", {})
        ref = meta.get("reference_cycle_pa")
        learnt = meta.get("reference", "mean" if ref is not None else "none")
        if reference:
            if learnt == "none":
                raise ValueError(
                    f"--reference: the model {model_path} learnt the pressure itself; a "
                    "reference cycle needs a model trained with --reference mean or map"
                )
            from jaxengine.cli.tdnn_records import reference_cycle

            ref = reference_cycle(reference, cylinder)
        elif learnt == "map":
            raise ValueError(
                f"--reference: the model {model_path} learnt each cycle's deviation from its "
                "operating point's mean cycle; give imported records of the test's operating "
                "point (--reference design.h5)"
            )
        items = {path: _load(model_path, path) for path in data}
        for path, (kind, what, _) in items.items():
            n = np.shape(what[0].result.crank_angle_deg)[-1] if kind == "measured" else None
            if reference and n is not None and n != len(ref):
                raise ValueError(
                    f"--reference {reference[0]}: {len(ref)} crank angles a cycle, --data {path} "
                    f"{n}; import both with the same --step-deg"
                )
        calibrated = True
        for kind, what, _ in items.values():
            if kind == "measured":  # one file, one unit: all in V when one record is not in Pa
                calibrated &= check_calibrated(what, uncalibrated=uncalibrated)
        rows = []
        for path, item in items.items():
            rows += _rows(model, model_path, path, item, cylinder, calibrated, ref)
        sizes = {r[1].size for r in rows}
        if len(sizes) > 1:
            other = next(r[0] for r in rows if r[1].size != rows[0][1].size)
            raise ValueError(
                f"--data: {rows[0][0]} has {rows[0][1].size} crank angles a cycle, {other} "
                "another grid; import them with one --step, or predict them apart"
            )
    except ValueError as e:
        _fail(str(e))
    except IndexError as e:  # a layout the checks above did not foresee: still one line
        _fail(f"{data[0]}: does not fit the model {model_path} ({e})")
    names = [r[0] for r in rows]
    fields = write_prediction(
        out,
        crank_angle_deg=rows[0][1],
        volume_m3=rows[0][2],
        pressure_true=np.concatenate([r[3] for r in rows]),
        pressure_pred=np.concatenate([r[4] for r in rows]),
        record_valid=np.concatenate([r[5] for r in rows]),
        record=np.concatenate([np.full(len(r[3]), i) for i, r in enumerate(rows)]),
        records=names,
        attrs={"model": str(model_path), "rate_hz": model.rate_hz, "cylinder": cylinder},
        unit_true="Pa" if calibrated else "V",
    )
    _summary(out, fields, calibrated, None if not reference else (ref, rows[0][1], rows[0][2]))


def _summary(out, fields, calibrated, reference=None) -> None:
    from jaxengine.cli.common import plural

    ok = fields["cycle_valid"].astype(bool)
    unit = "bar" if calibrated else "V"
    scale = 1e5 if calibrated else 1.0
    msg = f"{out}: {plural(ok.size, 'cycle')}, {int(ok.sum())} valid"
    if ok.any():
        err = (fields["pmax_pred"] - fields["pmax_true"])[ok] / scale
        msg += f"; peak pressure error mean {np.mean(err):+.3g} {unit}" if calibrated else ""
        msg += f", IMEP true {np.mean(fields['imep_true'][ok]) / scale:.3g} {unit}"
        if reference is not None and calibrated:
            from jaxengine.cli.prediction_file import cycle_labels

            b1 = cycle_labels(np.asarray(reference[0])[None], reference[1], reference[2])
            true = fields["pmax_true"][ok]
            rel = lambda p: np.median(np.abs(p - true) / true)
            msg += (
                f"; peak pressure error median {100 * rel(fields['pmax_pred'][ok]):.1f} % "
                f"(B1, the reference cycle alone: {100 * rel(b1['pmax'][0]):.1f} %)"
            )
    typer.echo(msg + ("" if calibrated else " (uncalibrated: measured traces in V)"))


def _predict_in_time(model, model_path, data, out, cylinder) -> None:
    """The record-file case: pressure in time, NaN-padded to the longest record."""
    import h5py
    import jax.numpy as jnp

    from estimators.metrics import r2
    from jaxengine.cli.tdnn import read_records

    recs = read_records(
        data,
        rate_hz=model.rate_hz,
        decimation=model.decimation,
        cylinder=cylinder,
        cycle_alpha=model.cycle_alpha,
    )
    rows = []
    for i, (x, y, t0) in enumerate(recs):
        if x.size < model.n_delays:
            raise ValueError(
                f"{data}: record {i} has {x.size} samples, shorter than the model's delay "
                f"window K = {model.n_delays}: give longer records."
            )
        p = np.asarray(model(jnp.asarray(x)))
        o = model.offset
        t = t0 + (o + np.arange(p.size)) / model.rate_hz
        rows.append((y[o : o + p.size], p, t))
    n = max(r[1].size for r in rows)

    def pad(k):
        a = np.full((len(rows), n), np.nan)
        for i, r in enumerate(rows):
            a[i, : r[k].size] = r[k]
        return a

    scores = np.array([float(r2(jnp.asarray(r[0]), jnp.asarray(r[1]))) for r in rows])
    with h5py.File(out, "w") as f:
        f.attrs["format"] = "jaxengine-prediction"
        f.attrs["model"] = str(model_path)
        f.attrs["rate_hz"] = model.rate_hz
        f.attrs["records"] = json.dumps([f"{data} record {i}" for i in range(len(rows))])
        for name, k, unit in (
            ("pressure_true", 0, "Pa"),
            ("pressure_pred", 1, "Pa"),
            ("time_s", 2, "s"),
        ):
            f.create_dataset(name, data=pad(k)).attrs["unit"] = unit
        f.create_dataset("r2", data=scores)
    typer.echo(f"R2 per record: {', '.join(f'{s:.4f}' for s in scores)}", err=True)
    typer.echo(f"wrote {out}")
