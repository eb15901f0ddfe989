"""`jaxengine observe`: the sliding-mode observer on a dataset, written for scoring.

Output HDF5 (one dataset per name, leading axis the operating point):

| name | shape | what |
|---|---|---|
| `crank_angle_deg` | [S] | the grid (deg, [-360, 360)), each cylinder's own axis |
| `pressure_true`, `pressure_pred` | [n_ops, C, n_cyl, S] | Pa, on that grid |
| `omega_true`, `omega_pred` | [n_ops, C, S] | rad/s of the sensor mass, cylinder 1's axis |
| `heat_release` | [n_ops, C, n_cyl, S] | J, cumulative from IVC, from the estimated pressure |
| `heat_release_fraction` | [n_ops, C, n_cyl] | total over the expected heat |
| `energy_fraction` | [n_ops, C, n_cyl] | energy balance of the event (what `misfire_pred` scores) |
| `misfire_true`, `misfire_pred`, `abnormal_pred`, `valid` | [n_ops, C, n_cyl] | uint8 flags |
| `pmax_true`, `pmax_pred`, `imep_true`, `imep_pred` | [n_ops, C, n_cyl] | Pa, per cycle |
| `pmax_deg_true`, `pmax_deg_pred`, `mfb50_true`, `mfb50_pred` | [n_ops, C, n_cyl] | deg |
| `cycle_valid` | [n_ops, C, n_cyl] | uint8, `valid` under the name every `predict` file uses |
| `invalid_reason` | [n_ops, C, n_cyl] | uint8: 0 valid, else a code of `invalid_reasons` |
| `ops/<field>` | [n_ops] | the operating points |

`valid = 0` exactly where `pressure_pred` is not finite over the whole cycle, and each such cycle
says why in `invalid_reason`. Imported records (`--data rec.h5`, repeatable) are observed from
their wheel edges with a law identified on `--design` recordings and give the per-cycle
prediction file of every `predict` verb instead (`jaxengine.cli.observe_records`).

!!! example
    ```bash
    jaxengine simulate --engine si-1cyl --speed 2000 --intake-pressure 0.8 --cycles 10 --out run.h5
    jaxengine observe --data run.h5 --out obs.h5
    ```
"""

import json
from pathlib import Path

import typer

from jaxengine.cli.common import one_line_errors, plural
from jaxengine.cli.output import check_output


# Why a cycle is not valid (`invalid_reason`); the first that applies is given.
INVALID_REASONS = {
    1: "the combustion event (IVC..EVO) is not wholly inside the record",
    2: "the record does not cover the whole cycle: no estimate outside IVC..EVO",
    3: "the offline refinement gave no finite pressure where the on-line observer did",
}


def observe(
    data: list[Path] = typer.Option(
        ...,
        "--data",
        help="A jaxengine dataset (run.h5) with the wheel sensor (tooth edge times) and a "
        "spark-ignition spec, or imported records (rec.h5; repeat for several files).",
    ),
    out: Path = typer.Option(..., "--out", help="Output HDF5 file (obs.h5)."),
    mode: str = typer.Option(
        "boundary", "--mode", help="boundary | sign | super_twisting | luenberger"
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out."),
    online: bool = typer.Option(
        False,
        "--online",
        help="Only the on-line (causal) observer; by default each recorded cycle's pressure is "
        "refined offline with its heat-release law fitted to the speed over the cycle.",
    ),
    design: list[Path] = typer.Option(
        None,
        "--design",
        help="Imported records: design recordings (one file per operating point) whose "
        "calibrated pressure gives the observer's Wiebe law; repeatable.",
    ),
    engine: str = typer.Option(
        None, "--engine", help="Imported records: the crank model, a preset or a twin TOML."
    ),
    intake_pressure: float = typer.Option(
        None,
        "--intake-pressure",
        help="Imported records: their intake pressure (bar); default the design point's.",
    ),
    uncalibrated: bool = typer.Option(
        False,
        "--uncalibrated",
        help="Imported records: accept records whose TDC or gain is not calibrated "
        "(pressure_true in V).",
    ),
    reference: str = typer.Option(
        "map",
        "--reference",
        help="Imported records: map (the design point's mean measured cycle plus the observer's "
        "per-cycle deviation from its own record mean) or none (the observer's pressure).",
    ),
):
    """Estimate cylinder pressure, speed and heat release from the tooth edge times; flag
    misfires per cylinder (paper 000's Luenberger sliding-mode observer).

    Example: `jaxengine observe --data run.h5 --out obs.h5`, run.h5 from `jaxengine simulate
    --engine si-1cyl --speed 2000 --intake-pressure 0.8 --cycles 10 --out run.h5`
    (`pressure_pred` refined offline, `pressure_online` the causal observer's; `--online` for
    that alone). A cycle whose estimate is not finite over the whole cycle has `valid = 0` and
    its reason in `invalid_reason`. Imported records (`jaxengine import`): `jaxengine observe
    --data test.h5 --design train.h5 --engine genset-196 --out pred.h5` writes the per-cycle
    prediction file of every `predict` verb; by default (`--reference map`) its pressure is the
    design point's mean cycle plus the observer's per-cycle deviation, scored beside B0 and B1.
    """
    with one_line_errors(KeyError):
        from jaxengine.cli.measured_data import load_measured

        if Path(data[0]).exists() and load_measured(data[0]) is not None:
            from jaxengine.cli.observe_records import observe_records_file

            check_output(out, overwrite)
            observe_records_file(
                data,
                design or [],
                out,
                engine=engine,
                intake_pressure=intake_pressure,
                uncalibrated=uncalibrated,
                online=online,
                mode=mode,
                reference=reference,
            )
            return
        if len(data) > 1:
            raise ValueError("--data: observe simulated datasets one at a time")
        _observe(data[0], out, mode, overwrite, online)


def invalid_reasons(obs):
    """[n_ops, C, n_cyl] uint8 codes of `INVALID_REASONS` (0: valid) of an observation."""
    import numpy as np

    event_inside = np.asarray(obs.valid)
    online_whole = np.all(np.isfinite(np.asarray(obs.pressure_online)), axis=-1)
    pred_whole = np.all(np.isfinite(np.asarray(obs.pressure)), axis=-1)
    code = np.zeros(event_inside.shape, np.uint8)
    code[~pred_whole] = np.where(online_whole, 3, 2)[~pred_whole]
    code[~event_inside] = 1
    return code


def _labels(pressure, theta, volume):
    """Per-cycle peak, its angle, IMEP and MFB50 [n_ops, C, n_cyl] of pressure [.., S] (Pa)."""
    import numpy as np

    from jaxengine.cli.prediction_file import cycle_labels

    p = np.asarray(pressure, np.float64)
    out = {}
    for c in range(p.shape[2]):
        for k, v in cycle_labels(p[:, :, c].reshape(-1, p.shape[-1]), theta, volume[c]).items():
            out.setdefault(k, np.full(p.shape[:3], np.nan))[:, :, c] = v.reshape(p.shape[:2])
    return out


def _observe(data, out, mode, overwrite, online=False):
    import h5py
    import numpy as np

    import jaxengine as je
    from estimators.observer import calibration_wiebe, observe_batch

    if not Path(data).exists():
        raise ValueError(f"{data}: no such file")
    check_output(out, overwrite)
    ds = je.io.load(data)
    if isinstance(ds.result, je.io.MeasuredResult):
        raise ValueError(
            f"{data}: imported records; give them with --design (the law's recordings) and "
            "--engine (the crank model)"
        )
    if ds.spec is None:
        raise ValueError(f"{data}: the dataset holds no engine spec")
    if "wheel" not in ds.sensors:
        raise ValueError(
            f"{data}: no wheel sensor (tooth edge times); simulate without --no-sensors"
        )
    res = ds.result
    for name in ("pressure", "omega", "wiebe", "misfire"):
        if not hasattr(res, name):
            raise ValueError(f"{data}: the result lacks '{name}'; simulate with all fields")
    n_ops, n_cycles, n_cyl, n_s = np.shape(res.pressure)
    from jaxengine.cli.progress import working

    what = f"observe {plural(n_ops, 'operating point')}" + ("" if online else " (offline)")
    with working(what):
        obs = observe_batch(
            ds.spec,
            ds.sensors["wheel"],
            speed_rpm=np.asarray(ds.ops.speed_rpm, dtype=float),
            intake_pressure_bar=np.asarray(ds.ops.intake_pressure_bar, dtype=float),
            wiebe=calibration_wiebe(res),
            n_cycles=n_cycles,
            n_samples=n_s,
            mode=mode,
            offline=not online,
        )
    reason = invalid_reasons(obs)
    valid = reason == 0
    tmp = Path(str(out) + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "jaxengine-observation"
        f.attrs["source"] = str(data)
        f.attrs["mode"] = mode
        f.attrs["offline"] = int(not online)
        f.attrs["invalid_reasons"] = json.dumps({str(k): v for k, v in INVALID_REASONS.items()})
        f["crank_angle_deg"] = np.asarray(obs.crank_angle_deg)[0]
        f["pressure_true"] = np.asarray(res.pressure)
        f["pressure_pred"] = np.asarray(obs.pressure)
        f["pressure_online"] = np.asarray(obs.pressure_online)
        f["omega_true"] = np.asarray(res.omega)
        f["omega_pred"] = np.asarray(obs.omega)
        f["heat_release"] = np.asarray(obs.heat_release)
        f["heat_release_fraction"] = np.asarray(obs.heat_release_fraction)
        f["energy_fraction"] = np.asarray(obs.energy_fraction)
        f["misfire_true"] = np.asarray(res.misfire).astype(np.uint8)
        f["misfire_pred"] = np.asarray(obs.misfire).astype(np.uint8)
        f["abnormal_pred"] = np.asarray(obs.abnormal).astype(np.uint8)
        f["valid"] = valid.astype(np.uint8)
        f["cycle_valid"] = valid.astype(np.uint8)
        vol = np.asarray(res.volume).reshape(-1, n_cyl, n_s)[0]
        for side, p in (("true", res.pressure), ("pred", obs.pressure)):
            for k, v in _labels(p, f["crank_angle_deg"][...], vol).items():
                f[f"{k}_{side}"] = v
        f["invalid_reason"] = reason
        for field in ("speed_rpm", "intake_pressure_bar", "spark_advance_deg"):
            f[f"ops/{field}"] = np.asarray(getattr(ds.ops, field))
    tmp.replace(out)
    mt, mp = np.asarray(res.misfire)[valid], np.asarray(obs.misfire)[valid]
    typer.echo(
        f"{out}: {plural(n_ops, 'operating point')} x {plural(n_cycles, 'cycle')} x "
        f"{plural(n_cyl, 'cylinder')}; misfires true {int(mt.sum())}, detected "
        f"{int((mt & mp).sum())}, false alarms {int((~mt & mp).sum())}"
    )
    for code, text in INVALID_REASONS.items():
        n = int(np.sum(reason == code))
        if n:
            typer.echo(f"  invalid ({code}): {plural(n, 'cycle')}, {text}")
