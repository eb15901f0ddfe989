"""`jaxengine train misfire` / `predict misfire`: the single-cylinder misfire detector on imported
records (`estimators.misfire.expansion`): a threshold on each cycle's work proxy from the crank
speed alone, learnt on training records, and the per-cycle prediction file.

!!! example
    ```bash
    jaxengine train misfire --data fired.h5 --data motored.h5 --out misfire.toml
    jaxengine predict misfire --model misfire.toml --data rec.h5 --out misfire_pred.h5
    ```

The prediction file (HDF5, one row per cycle of every record, in the order given):

| name | shape | what |
|---|---|---|
| `misfire_pred` | [n_cycles] | uint8, 1: the cycle misfired (0 where `cycle_valid` is 0) |
| `score` | [n_cycles] | the work proxy s (dimensionless; NaN where `cycle_valid` is 0) |
| `threshold` | attribute | the model's threshold: `misfire_pred` is `score < threshold` |
| `motored_true` | [n_cycles] | uint8, the import's verdict of the record (no combustion) |
| `cycle_valid` | [n_cycles] | uint8, 1: the record's cycle is valid and its score finite |
| `invalid_reason` | [n_cycles] | uint8, 0 or a code of the attribute `invalid_reasons` |
| `record` | [n_cycles] | the record of each cycle, into the attribute `records` |
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from jaxengine.cli.common import fail as _fail, plural
from jaxengine.cli.output import check_output


# Why a cycle has no verdict (`invalid_reason`; `cycle_valid` 0); the first that applies is given.
INVALID_REASONS = {
    1: "the record marks the cycle invalid (lost wheel edges, failed calibration or padding)",
    2: "the crank speed is not known over the score's windows (the time on the grid is not "
    "finite there)",
}


def train_misfire(
    data: list[Path] = typer.Option(
        ...,
        "--data",
        help="imported records (`jaxengine import`), fired and, if any, motored; repeat for "
        "several files.",
    ),
    out: Path = typer.Option(..., "--out", help="model file to write (.toml)."),
    half_width: float = typer.Option(
        45.0, "--half-width-deg", help="half width of each speed window (deg)."
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing --out."),
):
    """Learn the misfire threshold from training records: midway between the lowest work proxy
    of a fired cycle and the highest of a motored one (the import's verdict from the pressure),
    or, when no record is motored, midway between the lowest fired one and zero (no gas work).

    Example: `jaxengine train misfire --data train.h5 --out misfire.toml`
    """
    from estimators.misfire.expansion import expansion_threshold
    from jaxengine.cli.misfire_records import training_scores, write_model

    try:
        check_output(out, overwrite)
        fired, motored, base, layout, names = training_scores(data, half_width_deg=half_width)
        thr, facts = expansion_threshold(fired, motored)
        try:  # the trivial baseline, learnt the same way (stored for comparison only)
            base_thr = expansion_threshold(base["fired"], base["motored"])[0]
        except ValueError:
            base_thr = float("nan")
    except ValueError as e:
        _fail(str(e))
    write_model(
        out,
        threshold=thr,
        baseline_threshold=base_thr,
        half_width_deg=half_width,
        facts=facts,
        layout=layout,
        data=data,
    )
    typer.echo(
        f"wrote {out}: threshold {thr:.4g} from {plural(facts['n_fired'], 'fired cycle')} "
        f"(lowest {facts['fired_min']:.4g}) and {plural(facts['n_misfire'], 'motored cycle')}"
        + (f" (highest {facts['misfire_max']:.4g})" if facts["n_misfire"] else "")
        + f", {plural(len(names), 'record')}"
    )


def predict_misfire(
    model_path: Path = typer.Option(..., "--model", help="model file from `train misfire`."),
    data: list[Path] = typer.Option(
        ..., "--data", help="imported records (`jaxengine import`); repeat for several."
    ),
    out: Path = typer.Option(..., "--out", help="HDF5 file of the per-cycle verdicts."),
    uncalibrated: bool = typer.Option(
        False,
        "--uncalibrated",
        help="score records whose TDC or gain could not be calibrated instead of refusing them "
        "(the windows then sit where the import put TDC).",
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing --out."),
):
    """Flag misfired cycles of imported records from their crank speed; write one row per
    cycle: `misfire_pred`, `score`, `motored_true`, `cycle_valid`, `invalid_reason`, `record`.
    Records whose TDC or gain was not calibrated are refused unless `--uncalibrated`.

    Example: `jaxengine predict misfire --model misfire.toml --data test.h5 --out pred.h5`
    """
    from jaxengine import io
    from jaxengine.cli.measured_data import check_calibrated, load_measured
    from jaxengine.cli.misfire_records import (
        FIELDS,
        load_records,
        read_model,
        record_motored,
        record_scores,
    )

    cols = {k: [] for k in ("score", "valid", "motored", "record")}
    names: list[str] = []
    try:
        check_output(out, overwrite)
        model = read_model(model_path)
        for path in data:
            if not path.exists():
                raise ValueError(f"--data {path}: no such file")
        loaded = [(path, *load_records(path)) for path in data]
        for path, entries, layout in loaded:
            io.check_layout(
                model.get("trained_for") or {},
                layout,
                model=str(model_path),
                data=str(path),
                fields=FIELDS,
            )
            check_calibrated(entries, uncalibrated=uncalibrated)
        for path, entries, _ in loaded:
            ds = load_measured(path)[0]  # pyright: ignore[reportOptionalSubscript]
            for i, e in enumerate(entries):
                s, _, ok = record_scores(
                    e, half_width_deg=float(model["half_width_deg"]), uncalibrated_ok=uncalibrated
                )
                cols["score"].append(s)
                cols["valid"].append(ok)
                cols["motored"].append(np.full(s.size, record_motored(path, ds, i)))
                cols["record"].append(np.full(s.size, len(names)))
                names.append(e.name)
    except ValueError as e:
        _fail(str(e))
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    fields = _write(out, cat, names, model, model_path)
    ok = fields["cycle_valid"].astype(bool)
    mis = fields["misfire_pred"].astype(bool)
    typer.echo(
        f"{out}: {plural(ok.size, 'cycle')}, {int(ok.sum())} valid, "
        f"{int(mis.sum())} flagged misfired (threshold {float(model['threshold']):.4g})"
    )


def _write(out: Path, cat: dict, names: list[str], model: dict, model_path: Path) -> dict:
    import os

    import h5py

    score = cat["score"]
    code = np.zeros(score.shape, np.uint8)
    code[~np.isfinite(score)] = 2
    code[~cat["valid"].astype(bool)] = 1
    valid = code == 0
    thr = float(model["threshold"])
    fields = {
        "misfire_pred": (valid & (np.where(valid, score, np.inf) < thr)).astype(np.uint8),
        "score": np.where(valid, score, np.nan),
        "motored_true": cat["motored"].astype(np.uint8),
        "cycle_valid": valid.astype(np.uint8),
        "invalid_reason": code,
        "record": cat["record"].astype(np.int32),
    }
    tmp = Path(str(out) + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "jaxengine-prediction"
        f.attrs["estimator"] = "misfire"
        f.attrs["model"] = str(model_path)
        f.attrs["threshold"] = thr
        f.attrs["records"] = json.dumps(names)
        f.attrs["invalid_reasons"] = json.dumps({str(k): v for k, v in INVALID_REASONS.items()})
        for k, v in fields.items():
            f.create_dataset(k, data=v)
    os.replace(tmp, out)
    return fields
