"""`train lolimot` / `predict lolimot` on imported real records: each record one operating point,
its cycles labelled by R&W MFB50 of the calibrated measured pressure, the sensor reading the
wheel's crank speed alone (`MFB50Sensor.speed_only`: a record has no intake pressure), and the
per-cycle prediction file (`prediction_file`).
"""

from __future__ import annotations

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


def predict_records(sensor, model: Path, data: list[Path], out: Path, *, uncalibrated: bool):
    """Write the per-cycle prediction file of `sensor` (an `MFB50Sensor` with `speed_only`) on
    the imported records of `data`; ValueError naming the file and the mismatch."""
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
    fields = write_prediction(
        out,
        crank_angle_deg=theta,
        volume_m3=vol,
        pressure_true=cat["true"],
        mfb50_pred=cat["pred"],
        record_valid=cat["valid"],
        record=cat["record"],
        records=names,
        attrs={"model": str(model), "cylinder": int(sensor.cylinders[0])},
        unit_true="Pa" if calibrated else "V",
        extra={
            "mfb50_pred_ma14": cat["ma"],
            "misfire_filtered": cat["mis"].astype(np.uint8),
            "out_of_region": cat["far"].astype(np.uint8),
        },
    )
    ok = fields["cycle_valid"].astype(bool)
    e = (fields["mfb50_pred"] - fields["mfb50_true"])[ok]
    e = e[np.isfinite(e)]
    score = f"; MFB50 error vs R&W: sigma {np.std(e):.3f} deg" if e.size > 1 else ""
    typer.echo(f"{out}: {ok.size} cycles, {int(ok.sum())} estimated{score}")
