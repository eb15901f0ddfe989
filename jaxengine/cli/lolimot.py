"""`jaxengine predict lolimot`: the MFB50 virtual sensor on a dataset (`train lolimot` is in
`lolimot_train`).

!!! example
    ```bash
    jaxengine train lolimot --data run.h5 --out mfb50.eqx --crank crank.toml
    jaxengine predict lolimot --model mfb50.eqx --data test.h5 --out mfb50_pred.h5
    ```
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import typer

from jaxengine.cli.common import fail as _fail, plural
from jaxengine.cli.output import check_output


def check_out(out, overwrite):
    try:
        check_output(out, overwrite)
    except ValueError as err:
        _fail(str(err))


def load_dataset(path: Path):
    import jaxengine as je

    if not path.exists():
        _fail(f"{path}: no such file")
    try:
        return je.io.load(path)
    except Exception as err:  # je.io.DatasetError and friends: one line
        _fail(str(err))


# Why a cycle has no estimate (`invalid_reason`; `cycle_valid` 0); the first that applies is given.
INVALID_REASONS = {
    1: "the synthetic torque window (-36..36 deg of the firing TDC) is not wholly inside the "
    "record, or the speed there is missing",
    2: "the misfire filter flagged the cycle (no combustion to locate)",
    3: "the model gave no finite value for finite inputs",
}


def invalid_reasons(pred, inputs_finite, misfire):
    """[..., C, n_cyl] uint8 codes of `INVALID_REASONS` (0: a finite estimate)."""
    code = np.zeros(np.shape(pred), np.uint8)
    code[~np.isfinite(pred)] = 3
    code[np.asarray(misfire, bool)] = 2
    code[~np.asarray(inputs_finite, bool)] = 1
    return code


def _n_cylinders(ds):
    """The dataset's cylinder count (from its pressure, else its spec); None if it says none."""
    p = getattr(ds.result, "pressure", None)
    if p is not None:
        return int(np.shape(p)[-2])
    return None if ds.spec is None else int(ds.spec.n_cylinders)


def torque_inputs(spec, arrays, sensor, variant, cutoff_order, per_bar=False):
    import estimators as es
    from jaxengine.cli.progress import progress_bar

    mass = spec.crank.encoder_mass if sensor == "encoder" else spec.crank.sensor_mass
    out = []
    n = len(arrays["omega"])
    with progress_bar("synthetic torque", n, unit="operating point", what="ops") as update:
        for i, omega in enumerate(arrays["omega"]):
            ts = es.synthetic_torque(
                spec, omega, sensor_mass=mass, variant=variant, cutoff_order=cutoff_order
            )
            out.append(
                es.lolimot_inputs(
                    ts.windows, omega, arrays["intake_pressure_bar"][i], torque_per_bar=per_bar
                )
            )
            update(i + 1)
    return np.stack(out)


def predict_lolimot(
    model: Path = typer.Option(..., "--model", help="Model file from `jaxengine train lolimot`."),
    data: list[Path] = typer.Option(
        ...,
        "--data",
        help="Dataset to estimate, or imported records (`jaxengine import`; repeat for several).",
    ),
    out: Path = typer.Option(..., "--out", help="HDF5 file of the estimates."),
    timer: float = typer.Option(None, "--timer", help="Re-capture the wheel with this timer (Hz)."),
    seed: int = typer.Option(1, "--seed", help="Seed of the label transducer noise."),
    uncalibrated: bool = typer.Option(
        False,
        "--uncalibrated",
        help="Imported records whose TDC or gain could not be calibrated: score them in V "
        "(mfb50_true NaN) instead of refusing them.",
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out."),
    reference: list[Path] = typer.Option(
        None,
        "--reference",
        help="Imported records: records of the same operating point (repeatable) whose mean "
        "measured MFB50 (the spark map's value, B1) the sensor's per-cycle deviation is added to.",
    ),
):
    """Estimate MFB50 per operating point, cycle and cylinder; write labels, truth, estimates.

    Datasets in --out (each [n_ops, n_cycles, n_cyl], cylinders in the attribute `cylinders`):
    mfb50_label (bench R&W), mfb50_true (simulator), mfb50_pred, their 14-cycle moving averages
    mfb50_label_ma14, mfb50_true_ma14, mfb50_pred_ma14, misfire_filtered, out_of_region,
    cycle_valid (1 where mfb50_pred is finite) and invalid_reason (0, or why there is no estimate:
    the codes in the attribute `invalid_reasons`). The misfire filter uses the floor learnt in
    training; in-range, normal cycles are flagged out of region or as misfires at most at the
    rates of `estimators.mfb50.validation` (5 %, 1 %), measured on held-out cycles by `train`.

    Imported records (a model trained on records, reading the speed alone) give the per-cycle
    file of every `predict` verb (the CLI guide's table: `mfb50_true` R&W of the calibrated
    pressure, `mfb50_pred`, `cycle_valid`, ...), with `mfb50_pred_ma14`, `misfire_filtered` and
    `out_of_region`; records whose TDC or gain was not calibrated are refused unless
    `--uncalibrated`. With `--reference design.h5` (records of the same operating point)
    `mfb50_pred` is their mean MFB50 (B1, what a spark map gives) plus the sensor's per-cycle
    deviation from its own record mean, `mfb50_sensor` the sensor's own estimate.

    Example: `jaxengine predict lolimot --model mfb50.eqx --data test.h5 --out mfb50_pred.h5`
    """
    import h5py

    import estimators as es
    from jaxengine.cli.lolimot_records import predict_records
    from jaxengine.cli.measured_data import load_measured

    check_out(out, overwrite)
    if not model.exists():
        _fail(f"{model}: no such file")
    try:
        sensor = es.load_mfb50(model)
    except ValueError as err:
        _fail(str(err))
    for path in data:
        if not path.exists():
            _fail(f"--data {path}: no such file")
    if sensor.speed_only or load_measured(data[0]) is not None:
        try:
            return predict_records(
                sensor, model, data, out, uncalibrated=uncalibrated, reference=reference
            )
        except ValueError as err:
            _fail(str(err))
    if reference:
        _fail("--reference: imported records only; a simulated dataset has its true MFB50")
    if len(data) > 1:
        _fail(f"--data {data[1]}: a simulated dataset is predicted alone; one --data")
    src = data[0]
    ds = load_dataset(src)
    from estimators.mfb50.model_file import check_trained_for

    try:
        check_trained_for(model, ds, name=str(src))
    except ValueError as err:
        _fail(str(err))
    n_cyl = _n_cylinders(ds)
    if n_cyl is not None and max(sensor.cylinders) >= n_cyl:
        _fail(
            f"{src}: the model {model} estimates cylinders "
            f"{[c + 1 for c in sensor.cylinders]}, the dataset's engine has "
            f"{plural(n_cyl, 'cylinder')}; use a model trained on this engine"
        )
    try:
        arrays = es.dataset_arrays(
            ds,
            sensor.sensor,
            timer_hz=timer,
            seed=seed,
            misfire_min_threshold=sensor.misfire_min_threshold,
        )
    except ValueError as err:
        _fail(f"{src}: {err}")
    cyl = list(sensor.cylinders)
    preds, mas, flags, far, fin = [], [], [], [], []
    for i, omega in enumerate(arrays["omega"]):
        try:
            est = sensor(omega, arrays["intake_pressure_bar"][i], misfire=arrays["misfire"][i])
        except (ValueError, IndexError) as err:  # IndexError: a layout the model does not fit
            _fail(f"{src}: operating point {i}: {err}")
        preds.append(np.asarray(est.mfb50_deg))
        mas.append(np.asarray(est.mfb50_ma_deg))
        flags.append(np.asarray(est.misfire))
        far.append(np.asarray(est.out_of_region))
        x = sensor.inputs(omega, arrays["intake_pressure_bar"][i])
        fin.append(np.all(np.isfinite(x), axis=-1))
    n_avg = sensor.average_cycles
    label = arrays["label"][:, :, cyl]
    truth = arrays["truth"][:, :, cyl]
    fields = {
        "mfb50_label": label,
        "mfb50_true": truth,
        "mfb50_pred": np.stack(preds),
        "mfb50_label_ma14": es.moving_average_nan(label, n_avg, axis=1),
        "mfb50_true_ma14": es.moving_average_nan(truth, n_avg, axis=1),
        "mfb50_pred_ma14": np.stack(mas),
        "misfire_filtered": np.stack(flags),
        "out_of_region": np.stack(far),
    }
    reason = invalid_reasons(fields["mfb50_pred"], np.stack(fin), fields["misfire_filtered"])
    fields["cycle_valid"] = (reason == 0).astype(np.uint8)
    fields["invalid_reason"] = reason
    tmp = str(out) + ".tmp"
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "jaxengine-mfb50-prediction"
        f.attrs["cylinders"] = np.asarray(cyl) + 1
        f.attrs["model"] = str(model)
        f.attrs["data"] = str(src)
        f.attrs["header"] = json.dumps({"sensor": sensor.sensor, "variant": sensor.variant})
        f.attrs["invalid_reasons"] = json.dumps({str(k): v for k, v in INVALID_REASONS.items()})
        for k, v in fields.items():
            f.create_dataset(k, data=v)
        for k in ("speed_rpm", "intake_pressure_bar", "spark_advance_deg", "vis"):
            f.create_dataset(f"ops/{k}", data=np.asarray(getattr(ds.ops, k)))
    os.replace(tmp, out)
    e = (fields["mfb50_pred_ma14"] - fields["mfb50_label_ma14"])[:, 13:]
    e = e[np.isfinite(e)]
    msg = (
        f"{out}: {fields['mfb50_pred'].size} estimates; MA14 error vs label (first 13 cycles "
        f"dropped): sigma {np.std(e, ddof=1):.3f} deg, mean {np.mean(e):+.3f} deg"
        if e.size > 1
        else f"{out}: written (too few cycles to score)"
    )
    typer.echo(msg)
    n_far = int(np.sum(fields["out_of_region"]))
    typer.echo(f"  out of region: {plural(n_far, 'cycle')} of {reason.size}")
    for code, text in INVALID_REASONS.items():
        n = int(np.sum(reason == code))
        if n:
            typer.echo(f"  no estimate ({code}): {plural(n, 'cycle')}, {text}")
