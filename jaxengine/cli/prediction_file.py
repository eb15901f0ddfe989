"""The per-cycle prediction file every `predict` verb writes: one crank-angle grid aligned to the
record's firing TDC, the measured and predicted pressure of every cycle, and the labels a
calibration engineer reads from them.

| name | shape | unit | what |
|---|---|---|---|
| `crank_angle_deg` | [n_angles] | deg | the grid, firing TDC of the cylinder at 0 |
| `pressure_true`, `pressure_pred` | [n_cycles, n_angles] | Pa | measured (calibrated), estimated |
| `pmax_true`, `pmax_pred` | [n_cycles] | Pa | peak pressure |
| `pmax_deg_true`, `pmax_deg_pred` | [n_cycles] | deg | its angle |
| `imep_true`, `imep_pred` | [n_cycles] | Pa | net IMEP |
| `mfb50_true`, `mfb50_pred` | [n_cycles] | deg | R&W MFB50 (NaN: misfire or no estimate) |
| `cycle_valid` | [n_cycles] | 0/1 | 1: both traces finite and the record's cycle valid |
| `invalid_reason` | [n_cycles] | code | 0, or why not valid (attribute `invalid_reasons`) |
| `record` | [n_cycles] | index | the record of each cycle, into the attribute `records` |

With `--uncalibrated`, `pressure_true` is the transducer voltage and its labels are in V (the
attribute `unit_true` says so; `mfb50_true` is NaN: the offset is not known).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np


INVALID_REASONS = {
    1: "the record marks the cycle invalid (lost wheel edges, failed calibration or padding)",
    2: "the measured pressure is not finite over the whole cycle",
    3: "the estimator gave no value for the whole cycle (a TDNN before its delay window "
    "filled; the MFB50 sensor on a cycle its misfire filter flagged or without the speed of "
    "its synthetic-torque window)",
}


def invalid_reason(record_valid, p_true, p_pred) -> np.ndarray:
    """[n_cycles] uint8 codes of `INVALID_REASONS` (0: valid); the first that applies."""
    code = np.zeros(np.shape(record_valid), np.uint8)
    code[~np.all(np.isfinite(p_pred), axis=-1)] = 3
    code[~np.all(np.isfinite(p_true), axis=-1)] = 2
    code[~np.asarray(record_valid, bool)] = 1
    return code


def cycle_labels(pressure, crank_angle_deg, volume_m3, *, mfb50: bool = True) -> dict:
    """Per-cycle `pmax`, `pmax_deg`, `imep` and `mfb50` (Pa, deg; [n_cycles], NaN for a cycle
    with a non-finite sample) of `pressure` [n_cycles, n_angles] on `crank_angle_deg` [n_angles]
    with the cylinder's `volume_m3` [n_angles].

    !!! example
        ```python
        import numpy as np
        from jaxengine.analysis import synthetic_cycle
        from jaxengine.cli.prediction_file import cycle_labels
        th = np.arange(-360.0, 360.0, 1.0)
        c = synthetic_cycle(th, heat_j=250.0)
        cycle_labels(c["pressure"][None], th, c["volume"])["pmax"].shape   # (1,)
        ```
    """
    from jaxengine import analysis

    p = np.atleast_2d(np.asarray(pressure, np.float64))
    th = np.asarray(crank_angle_deg, np.float64)
    v = np.asarray(volume_m3, np.float64).reshape(-1)
    out = {k: np.full(p.shape[0], np.nan) for k in ("pmax", "pmax_deg", "imep", "mfb50")}
    ok = np.all(np.isfinite(p), axis=1)
    if not ok.any():
        return out
    pm, deg = analysis.peak_pressure(p[ok], th)
    out["pmax"][ok], out["pmax_deg"][ok] = np.asarray(pm), np.asarray(deg)
    out["imep"][ok] = np.asarray(analysis.imep(p[ok], v))
    if mfb50:
        rw = analysis.rassweiler_whitrow(p[ok], v, th)
        out["mfb50"][ok] = np.where(np.asarray(rw.misfire), np.nan, np.asarray(rw.mfb50_deg))
    return out


def write_prediction(
    out: Path,
    *,
    crank_angle_deg,
    volume_m3,
    pressure_true,
    pressure_pred=None,
    mfb50_pred=None,
    record_valid,
    record,
    records: list[str],
    attrs: dict,
    unit_true: str = "Pa",
    extra: dict | None = None,
) -> dict:
    """Write the per-cycle prediction file (the table above) to `out`, atomically; return its
    per-cycle fields. `pressure_pred` None: an estimator of MFB50 only (`mfb50_pred` [n_cycles]);
    otherwise `mfb50_pred` defaults to R&W on `pressure_pred`. `extra`: the estimator's own
    per-cycle fields [n_cycles], written beside.

    !!! example
        ```python
        import tempfile, numpy as np
        from pathlib import Path
        from jaxengine.analysis import synthetic_cycle
        from jaxengine.cli.prediction_file import write_prediction
        th = np.arange(-360.0, 360.0, 1.0)
        c = synthetic_cycle(th, heat_j=250.0)
        p = np.stack([c["pressure"]] * 2)
        f = write_prediction(Path(tempfile.mkdtemp()) / "pred.h5", crank_angle_deg=th,
                             volume_m3=c["volume"], pressure_true=p, pressure_pred=p,
                             record_valid=[True, False], record=[0, 0], records=["run.h5"],
                             attrs={"model": "tdnn.eqx"})
        f["cycle_valid"].tolist()   # [1, 0]
        ```
    """
    import h5py

    th = np.asarray(crank_angle_deg, np.float64)
    true = np.atleast_2d(np.asarray(pressure_true, np.float64))
    pred = None if pressure_pred is None else np.atleast_2d(np.asarray(pressure_pred, np.float64))
    calibrated = unit_true == "Pa"
    fields: dict[str, np.ndarray] = {}
    for side, p in (("true", true), ("pred", pred)):
        if p is None:
            continue
        for k, v in cycle_labels(p, th, volume_m3, mfb50=calibrated or side == "pred").items():
            fields[f"{k}_{side}"] = v
    if mfb50_pred is not None:
        fields["mfb50_pred"] = np.asarray(mfb50_pred, np.float64).reshape(-1)
    estimate = pred if pred is not None else fields["mfb50_pred"][:, None]
    reason = invalid_reason(record_valid, true, estimate)
    fields["cycle_valid"] = (reason == 0).astype(np.uint8)
    fields["invalid_reason"] = reason
    fields.update(extra or {})
    units = {"pmax": unit_true, "imep": unit_true, "pmax_deg": "deg", "mfb50": "deg"}
    tmp = Path(str(out) + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "jaxengine-prediction"
        f.attrs["format_version"] = 2  # 2: per cycle on the crank-angle grid
        f.attrs["unit_true"] = unit_true
        f.attrs["records"] = json.dumps(list(records))
        f.attrs["invalid_reasons"] = json.dumps({str(k): v for k, v in INVALID_REASONS.items()})
        for k, v in attrs.items():
            f.attrs[k] = v
        f.create_dataset("crank_angle_deg", data=th).attrs["unit"] = "deg"
        f.create_dataset("pressure_true", data=true).attrs["unit"] = unit_true
        if pred is not None:
            f.create_dataset("pressure_pred", data=pred).attrs["unit"] = "Pa"
        for k, v in fields.items():
            d = f.create_dataset(k, data=v)
            unit = units.get(k.rsplit("_", 1)[0])
            if unit:
                d.attrs["unit"] = "Pa" if k.endswith("_pred") and unit == unit_true else unit
        f.create_dataset("record", data=np.asarray(record, np.int32))
    os.replace(tmp, out)
    return fields
