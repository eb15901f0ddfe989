"""`train lolimot` / `predict lolimot` on imported real records: each record one operating point,
its cycles labelled by R&W MFB50 of the calibrated measured pressure, the sensor reading the
wheel's crank speed alone (`MFB50Sensor.speed_only`: a record has no intake pressure), and the
per-cycle prediction file (`prediction_file`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from jaxengine.cli.measured_data import (
    RATE_FIELDS,
    check_calibrated,
    record_cycles,
)


def file_arrays(entries, spec, *, first_key: int = 0):
    """(the keys of `estimators.dataset_arrays`, records stacked [n_records, C, ...], and each
    record's key for B1: its mean speed, -1 for the load it does not know, its number from
    `first_key`) of an imported dataset's records."""
    from estimators.mfb50 import record_arrays

    rows = [record_arrays(e.result, spec) for e in entries]
    out = {
        k: np.stack([r[k] for r in rows])
        for k in ("omega", "misfire", "misfire_excess", "label", "truth", "misfire_true")
    }
    out["intake_pressure_bar"] = np.full(len(rows), np.nan)  # not measured
    out["spec"] = spec
    keys = [
        (round(float(np.nanmean(r["omega"])) * 30.0 / np.pi, 3), -1.0, float(first_key + i))
        for i, r in enumerate(rows)
    ]
    return out, keys


def trained_layout(path: Path, ds) -> dict:
    """The layout a sensor trained on imported records is bound to (`measured_layout`)."""
    from jaxengine.cli.measured_data import measured_entries, measured_layout

    return measured_layout(path, ds, measured_entries(path, ds))


def check_encoder(sensor: str) -> None:
    if sensor != "wheel":
        raise ValueError(
            f"--sensor {sensor}: imported records hold the wheel's tooth edges only; use "
            "--sensor wheel"
        )


def reference_mfb50(paths: list[Path]) -> float:
    """The mean R&W MFB50 (deg) of the valid cycles of the calibrated imported records of
    `paths`: the spark map's value at their operating point (B1); ValueError naming the file.

    !!! example
        ```python
        import os, tempfile, jaxengine as je
        from jaxengine.cli.lolimot_records import reference_mfb50
        from jaxengine.recording import import_recordings, records_dataset, synthetic_recording
        spec = je.presets.get("si-1cyl")
        d = tempfile.mkdtemp()
        synthetic_recording(spec, path=os.path.join(d, "run.txt"), duration_s=0.4, heat_j=400.0)
        done, _ = import_recordings([os.path.join(d, "run.txt")], spec)
        je.io.save(os.path.join(d, "ref.h5"), records_dataset(done, spec))
        round(reference_mfb50([os.path.join(d, "ref.h5")]))
        ```
    """
    from jaxengine.cli.measured_data import reference_entries
    from jaxengine.cli.prediction_file import cycle_labels

    labels = []
    for e in reference_entries(paths):
        th, v, p, valid = record_cycles(e, 0)
        mfb = cycle_labels(p, th, v)["mfb50"][valid]
        labels.append(mfb[np.isfinite(mfb)])
    cat = np.concatenate(labels) if labels else np.zeros(0)
    if cat.size == 0:
        raise ValueError(f"--reference {paths[0]}: no valid fired cycle to take the MFB50 of")
    return float(np.mean(cat))


def on_the_map(pred, record, reference_deg: float) -> np.ndarray:
    """`reference_deg` plus each record's per-cycle deviation of `pred` [n_cycles] (deg) from
    its mean over that record's finite estimates; NaN stays NaN.

    !!! example
        ```python
        import numpy as np
        from jaxengine.cli.lolimot_records import on_the_map
        on_the_map(np.array([10.0, 14.0, np.nan, 30.0]), np.array([0, 0, 0, 1]), 20.0).tolist()
        # [18.0, 22.0, nan, 20.0]
        ```
    """
    pred = np.asarray(pred, np.float64)
    out = np.full(pred.shape, np.nan)
    for i in np.unique(record):
        k = (np.asarray(record) == i) & np.isfinite(pred)
        if k.any():
            out[k] = reference_deg + pred[k] - pred[k].mean()
    return out


def predict_records(
    sensor,
    model: Path,
    data: list[Path],
    out: Path,
    *,
    uncalibrated: bool,
    reference: list[Path] | None = None,
):
    """Write the per-cycle prediction file of `sensor` (an `MFB50Sensor` with `speed_only`) on
    the imported records of `data`; with `reference` (imported records of the same operating
    point) `mfb50_pred` is their mean MFB50 plus the sensor's per-cycle deviation
    (`on_the_map`). ValueError naming the file and the mismatch."""
    import jax.numpy as jnp

    from estimators.mfb50 import filled_speed
    from estimators.mfb50.model_file import read_header
    from estimators.misfire.segment_time import segment_time_misfire
    from jaxengine import io
    from jaxengine.cli.measured_data import load_measured
    from jaxengine.cli.prediction_file import write_prediction

    trained = read_header(model).get("trained_for") or {}
    loaded = []
    for path in data:
        m = load_measured(path)
        if m is None:
            raise ValueError(
                f"--data {path}: not imported records; predict simulated datasets one at a time"
            )
        fields = io.LAYOUT_FIELDS + RATE_FIELDS
        io.check_layout(trained, m[2], model=str(model), data=str(path), fields=fields)
        loaded.append((path, m))
    if not sensor.speed_only:
        raise ValueError(
            f"{model}: the model reads the intake pressure, which imported records do not "
            "have; train it on imported records (`train lolimot --data rec.h5`)"
        )
    calibrated = True
    for _, (_, entries, _) in loaded:
        calibrated &= check_calibrated(entries, uncalibrated=uncalibrated)
    cols = {k: [] for k in ("true", "valid", "pred", "ma", "mis", "far", "record")}
    names, theta, vol = [], None, None
    for _, (_, entries, _) in loaded:
        for e in entries:
            th, v, p, valid = record_cycles(e, sensor.cylinders[0], calibrated=calibrated)
            if theta is None:
                theta, vol = th, v
            elif th.size != theta.size:
                raise ValueError(
                    f"--data: {e.name} has {th.size} crank angles a cycle, {names[0]} "
                    f"{theta.size}; import them with one --step, or predict them apart"
                )
            omega = filled_speed(e.result)
            det = segment_time_misfire(
                jnp.asarray(omega), sensor.spec, min_threshold=sensor.misfire_min_threshold
            )
            flagged = np.asarray(det.misfire, bool)
            # an invalid cycle gets no estimate and stays out of the moving average
            est = sensor(omega, np.nan, misfire=flagged | ~valid[:, None])
            cols["true"].append(p)
            cols["valid"].append(valid)
            cols["pred"].append(np.asarray(est.mfb50_deg)[:, 0])
            cols["ma"].append(np.asarray(est.mfb50_ma_deg)[:, 0])
            cols["mis"].append(flagged[:, sensor.cylinders[0]] & valid)
            cols["far"].append(np.asarray(est.out_of_region)[:, 0])
            cols["record"].append(np.full(len(p), len(names)))
            names.append(e.name)
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    b1 = None if not reference else reference_mfb50(reference)
    sensor_mfb50 = cat["pred"]
    if b1 is not None:
        cat["pred"] = on_the_map(sensor_mfb50, cat["record"], b1)
    fields = write_prediction(
        out,
        crank_angle_deg=theta,
        volume_m3=vol,
        pressure_true=cat["true"],
        mfb50_pred=cat["pred"],
        record_valid=cat["valid"],
        record=cat["record"],
        records=names,
        attrs={
            "model": str(model),
            "cylinder": int(sensor.cylinders[0]),
            "reference": json.dumps([str(r) for r in reference or []]),
        },
        unit_true="Pa" if calibrated else "V",
        extra={
            "mfb50_sensor": sensor_mfb50,
            "mfb50_pred_ma14": cat["ma"],
            "misfire_filtered": cat["mis"].astype(np.uint8),
            "out_of_region": cat["far"].astype(np.uint8),
        },
    )
    ok = fields["cycle_valid"].astype(bool)
    t, e = fields["mfb50_true"][ok], (fields["mfb50_pred"] - fields["mfb50_true"])[ok]
    fin = np.isfinite(e)
    score = ""
    if fin.sum() > 1:
        score = f"; MFB50 error vs R&W: median {np.median(np.abs(e[fin])):.2f} deg, RMSE "
        score += f"{np.sqrt(np.mean(e[fin] ** 2)):.2f} deg"
        if b1 is not None:
            eb = b1 - t[fin]
            score += f" (B1, the reference's mean: {np.median(np.abs(eb)):.2f}, "
            score += f"{np.sqrt(np.mean(eb**2)):.2f} deg)"
    typer.echo(f"{out}: {ok.size} cycles, {int(ok.sum())} estimated{score}")
