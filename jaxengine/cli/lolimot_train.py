"""`jaxengine train lolimot`: the MFB50 virtual sensor trained on one or more simulated datasets
or imported real records (`lolimot_records`), checked on held-out cycles against its baselines
before it is saved.

!!! example
    ```bash
    jaxengine train lolimot --data a.h5 --data b.h5 --out mfb50.eqx --crank crank.toml
    jaxengine train lolimot --data run.h5 --out mfb50.eqx --strict   # refuse a useless model
    jaxengine train lolimot --data rec.h5 --data rec2.h5 --out mfb50.eqx  # imported records
    ```
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from jaxengine.cli.common import fail as _fail, plural
from jaxengine.cli.lolimot import check_out, load_dataset, torque_inputs


def _same_engine(first: Path, ds0, path: Path, ds) -> None:
    import jaxengine as je

    a, b = je.io.layout(ds0), je.io.layout(ds)
    for field in ("engine", "n_cylinders", "firing_angles_deg"):
        if field in a and field in b and a[field] != b[field]:
            _fail(
                f"--data {path}: {field} {b[field]} differs from {first}'s {a[field]}; "
                "train one model per engine"
            )


def _pad(a, n_cycles):
    """`a` [n_ops, C, ...] padded with NaN (False for flags) cycles to `n_cycles`."""
    a = np.asarray(a)
    widths = [(0, 0), (0, n_cycles - a.shape[1])] + [(0, 0)] * (a.ndim - 2)
    if a.dtype == bool:
        return np.pad(a, widths, constant_values=False)
    return np.pad(a.astype(np.float64), widths, constant_values=np.nan)


def _read_all(data: list[Path], sensor, timer, seed):
    """Per operating point of every file: the arrays of `dataset_arrays`, padded to one cycle
    count and stacked, with each point's nominal key and each file's first dataset."""
    import estimators as es
    from jaxengine.cli.lolimot_records import file_arrays
    from jaxengine.cli.measured_data import check_calibrated, is_measured, measured_entries

    per_file, first, n_records = [], None, 0
    for path in data:
        ds = load_dataset(path)
        if first is None:
            first = (path, ds)
        else:
            _same_engine(first[0], first[1], path, ds)
            if is_measured(ds) != is_measured(first[1]):
                _fail(
                    f"--data {path}: imported records and simulated datasets train different "
                    "sensors (without and with the intake pressure); train on one kind"
                )
        if is_measured(ds):  # each record its own operating point, labelled by its pressure
            try:
                entries = measured_entries(path, ds)
                check_calibrated(entries, verb="train")
                arrays, keys = file_arrays(entries, ds.spec, first_key=n_records)
            except ValueError as err:
                _fail(str(err))
            n_records += len(keys)
            per_file.append((path, ds, arrays, keys))
            continue
        try:
            arrays = es.dataset_arrays(ds, sensor, timer_hz=timer, seed=seed)
        except ValueError as err:
            _fail(f"{path}: {err}")
        ops = ds.ops
        keys = [
            (round(float(s), 3), round(float(p), 4), round(float(a), 3))
            for s, p, a in zip(
                np.ravel(ops.speed_rpm),
                np.broadcast_to(np.asarray(ops.intake_pressure_bar), (ds.n_ops,)),
                np.broadcast_to(np.asarray(ops.spark_advance_deg), (ds.n_ops,)),
                strict=True,
            )
        ]
        per_file.append((path, ds, arrays, keys))
    assert first is not None
    return per_file, first[1]


def train_lolimot(
    data: list[Path] = typer.Option(
        ...,
        "--data",
        help="Training data: a dataset (`jaxengine simulate`) or imported records (`jaxengine "
        "import`: the sensor then reads the speed alone); repeat for several.",
    ),
    out: Path = typer.Option(..., "--out", help="Model file to write (.eqx)."),
    crank: Path = typer.Option(
        None,
        "--crank",
        help="Crank spec TOML (e.g. from `jaxengine fit crank`); default: identify it from the "
        "first --data.",
    ),
    sensor: str = typer.Option(
        "wheel",
        "--sensor",
        help="wheel (60-2 on the flywheel, every cylinder) or encoder (1 deg at the free end, "
        "cylinder 1).",
    ),
    variant: str = typer.Option(
        "flexible", "--variant", help="Synthetic torque: flexible or rigid."
    ),
    models: int = typer.Option(5, "--models", help="M, the number of local linear models."),
    sigma: float = typer.Option(0.24, "--sigma", help="sigma_L, width over extent."),
    cutoff_order: float = typer.Option(
        5.0, "--cutoff-order", help="Regularisation of the synthetic torque (engine orders)."
    ),
    per_bar: bool = typer.Option(
        True,
        "--torque-per-bar/--paper-inputs",
        help="Divide the torque inputs by the intake pressure (default) or use the paper's raw "
        "N m.",
    ),
    train_average: int = typer.Option(
        4,
        "--train-average",
        help="Fit on n-cycle averages of the training inputs and labels (errors in variables); "
        "1 = per cycle.",
    ),
    val_fraction: float = typer.Option(
        0.25,
        "--val-fraction",
        help="Last share of each operating point's cycles held out to score the model against "
        "B0/B1 and to measure its flag rates.",
    ),
    strict: bool = typer.Option(
        False, "--strict", help="Fail (exit 1, nothing written) when the model does not beat B1."
    ),
    fine_tune: bool = typer.Option(
        False,
        "--fine-tune/--no-fine-tune",
        help="Gradient fine-tuning after LOLIMOT on the learning cycles (it did not help on "
        "the protocol).",
    ),
    timer: float = typer.Option(
        None,
        "--timer",
        help="Re-capture the wheel with this timer (Hz) instead of the stored edge times.",
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the label transducer noise."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out."),
):
    """Train the MFB50 virtual sensor (synthetic torque + LOLIMOT) on simulated datasets or on
    imported real records (labels: R&W MFB50 of the calibrated pressure; inputs: the wheel's
    speed alone, the records having no intake pressure; the crank: the import's engine unless
    --crank).

    The last `--val-fraction` of each point's cycles is held out: the model's per-cycle RMSE
    there is printed beside B0 (mean MFB50 of all training cycles) and B1 (mean of the same
    point's), with the share of those cycles flagged out of region or as misfires. A model that
    does not beat B1 is saved with a warning, or refused with `--strict`.

    Example: `jaxengine train lolimot --data a.h5 --data b.h5 --out mfb50.eqx --crank crank.toml`
    """
    import jaxengine as je
    from jaxengine.cli.progress import progress_bar, working

    check_out(out, overwrite)
    if sensor not in ("wheel", "encoder"):
        _fail(f"--sensor {sensor!r}: use wheel or encoder")
    if variant not in ("flexible", "rigid"):
        _fail(f"--variant {variant!r}: use flexible or rigid")
    if train_average < 1:
        _fail(f"--train-average {train_average}: use 1 or more cycles")
    if not 0.0 < val_fraction < 0.5:
        _fail(f"--val-fraction {val_fraction}: use a share in (0, 0.5)")
    import estimators as es
    import fit
    from estimators.mfb50 import SPEED_INPUT_NAMES, validation as val
    from estimators.misfire.calibrate import misfire_floor
    from jaxengine.cli.lolimot_records import check_encoder, trained_layout
    from jaxengine.cli.measured_data import is_measured

    per_file, ds0 = _read_all(list(data), sensor, timer, seed)
    spec = per_file[0][2]["spec"]
    speed_only = is_measured(ds0)  # a record has no intake pressure: the speed alone
    names = SPEED_INPUT_NAMES if speed_only else es.INPUT_NAMES
    if speed_only:
        try:
            check_encoder(sensor)
        except ValueError as err:
            _fail(str(err))
        per_bar = False
    if crank is not None:
        try:
            crank_spec = je.load_spec(crank)
        except Exception as err:
            _fail(f"--crank {crank}: {err}")
        source = str(crank)
    elif speed_only:  # records are no simulation to identify the crank on: the import's spec
        crank_spec, source = spec, "the imported records' engine"
    else:
        pick = np.linspace(0, ds0.n_ops - 1, min(3, ds0.n_ops)).round().astype(int)
        with working("crank fit (no --crank given)"):
            crank_spec, report = fit.identify_crank(spec, ds0.select(np.unique(pick)))
        source = "fit.identify_crank: " + (
            report.summary() if hasattr(report, "summary") else "done"
        )
        typer.echo(source, err=True)
    cyl = [0] if sensor == "encoder" else list(range(spec.n_cylinders))
    n_c = max(a["omega"].shape[1] for _, _, a, _ in per_file)
    parts: dict[str, list] = {k: [] for k in ("x", "y", "mis", "true", "excess", "held")}
    points = []
    for path, _, a, keys in per_file:
        c = a["omega"].shape[1]
        try:
            held = val.split_cycles(c, val_fraction)
        except ValueError as err:
            _fail(f"--data {path}: {err}")
        x = torque_inputs(crank_spec, a, sensor, variant, cutoff_order, per_bar)[:, :, cyl]
        x = x[..., : len(names)]  # speed_only: without the (unknown) intake pressure
        parts["x"].append(_pad(x, n_c))
        parts["y"].append(_pad(a["label"][:, :, cyl], n_c))
        parts["mis"].append(_pad(a["misfire"][:, :, cyl], n_c))
        parts["true"].append(_pad(a["misfire_true"][:, :, cyl], n_c))
        parts["excess"].append(_pad(a["misfire_excess"][:, :, cyl], n_c))
        parts["held"].append(_pad(np.broadcast_to(held, (len(keys), c)), n_c))
        points += keys
    x, y, mis, true, excess, held = (np.concatenate(parts[k]) for k in parts)
    good = np.all(np.isfinite(x), axis=-1) & np.isfinite(y) & ~mis
    learn = good & ~held[:, :, None]
    if learn.sum() < 4 * (x.shape[-1] + 1):
        _fail(f"{data[0]}: only {int(learn.sum())} usable cycles; simulate more points or cycles")
    # The misfire filter's floor from the learning cycles whose truth is known.
    floor, floor_facts = misfire_floor(
        np.where(held[:, :, None], np.nan, excess), true & ~held[:, :, None]
    )
    lo, hi = x[good].min(0), x[good].max(0)
    xf, yf = fit.cycle_averaged(x, np.where(learn, y, np.nan), learn, train_average)

    def fit_on(use):
        xf, yf = fit.cycle_averaged(x, np.where(use, y, np.nan), use, train_average)
        return fit.lolimot(
            xf,
            yf,
            n_models=models,
            sigma=sigma,
            input_range=(lo, hi),
            input_names=names,
            region_inputs=x[use],
        )

    # Points left out of a second fit: how the model does where it has no record (B1 has none).
    out_pts = _interior_points(points)
    point_scores = None
    if out_pts.size:
        keep = learn & ~np.isin(np.arange(len(points)), out_pts)[:, None, None]
        with working(f"LOLIMOT without {plural(out_pts.size, 'interior point')}"):
            m_out, _ = fit_on(keep)
        b0_out = float(y[keep].mean())
        e_model = np.concatenate(
            [np.asarray(m_out(x[i][good[i]])) - y[i][good[i]] for i in out_pts]
        )
        e_b0 = np.concatenate([b0_out - y[i][good[i]] for i in out_pts])
        point_scores = {
            "model": float(np.sqrt(np.mean(e_model**2))),
            "B0": float(np.sqrt(np.mean(e_b0**2))),
        }
    with working(f"LOLIMOT, {plural(models, 'local model')}"):
        model, rep = fit_on(learn)
    tuned_summary = None
    if fine_tune:
        with progress_bar("fine-tune", unit="step") as update:
            model, trep = fit.fine_tune_lolimot(
                model,
                x[learn],
                y[learn],
                steps=2000,
                learning_rate=2e-3,
                patience=15,
                progress=update,
            )
        tuned_summary = trep.summary()
    pred = np.full(y.shape, np.nan)
    far = np.zeros(y.shape, bool)
    fin = np.all(np.isfinite(x), axis=-1)
    pred[fin] = np.asarray(model(x[fin]))
    far[fin] = np.asarray(model.out_of_region(x[fin]))
    try:
        scores = val.validation_rmse(pred, y, good, held, points)
    except ValueError as err:
        _fail(f"{data[0]}: {err}")
    normal = held[:, :, None] & fin & ~true
    rate_far = val.flag_rate(far, normal & good)
    rate_mis = val.flag_rate(mis & (excess > floor), normal)
    _report(scores, rate_far, rate_mis, floor)
    msg = ""
    if not scores["model"] < scores["B1"]:
        msg = (
            f"the model (RMSE {scores['model']:.3f} deg) does not beat B1, the mean MFB50 of "
            f"its operating point ({scores['B1']:.3f} deg), on the held-out cycles"
        )
    if point_scores is None:
        typer.echo("no interior operating point to leave out: new points not checked", err=True)
    else:
        typer.echo(
            f"left-out points ({plural(out_pts.size, 'point')}, refitted without them) RMSE: "
            f"model {point_scores['model']:.3f} deg, B0 {point_scores['B0']:.3f} deg",
            err=True,
        )
        if not point_scores["model"] < point_scores["B0"] and not msg:
            msg = (
                f"on operating points left out of training the model (RMSE "
                f"{point_scores['model']:.3f} deg) does not beat B0 ({point_scores['B0']:.3f} "
                "deg), the mean MFB50 of all training cycles"
            )
    if msg:
        if strict:
            _fail(msg + "; nothing written (more points or cycles, or another --models)")
        typer.echo(f"warning: {msg}; --strict refuses such a model", err=True)
    sensor_model = es.MFB50Sensor(
        model=model,
        spec=crank_spec,
        sensor=sensor,
        variant=variant,
        cutoff_order=cutoff_order,
        cylinders=tuple(cyl),
        torque_per_bar=per_bar,
        misfire_min_threshold=floor,
        speed_only=speed_only,
    )
    rmse = float(np.sqrt(np.mean((pred - y)[learn] ** 2)))
    meta = {
        "data": [str(p) for p in data],
        "crank": source,
        "n_cycles_trained": int(learn.sum()),
        "lolimot_rmse_deg": rep.rmse.tolist(),
        "fine_tune": tuned_summary,
        "train_rmse_deg": rmse,
        "train_average": train_average,
        "val_fraction": val_fraction,
        "val_rmse_deg": scores,
        "left_out_points_rmse_deg": point_scores,
        "val_out_of_region_rate": rate_far,
        "val_misfire_false_alarm_rate": rate_mis,
        "misfire_floor": floor_facts,
    }
    layout = trained_layout(data[0], ds0) if speed_only else ds0
    es.save_mfb50(out, sensor_model, meta=meta, trained_for=layout)
    typer.echo(f"{out}: M={models} sigma_L={sigma} on {int(learn.sum())} cycles")


def _interior_points(points) -> np.ndarray:
    """Indices of up to a fifth of the points (at least one) whose speed and intake pressure lie
    strictly inside the others' range: left out, the model interpolates to them."""
    a = np.asarray([k[:2] for k in points], np.float64)
    inside = [
        i
        for i in range(len(a))
        if np.all((a[i] > np.delete(a, i, 0).min(0)) & (a[i] < np.delete(a, i, 0).max(0)))
    ]
    n = max(1, len(points) // 5)
    return np.asarray(inside[:: max(1, len(inside) // n)][:n], int)


def _report(scores, rate_far, rate_mis, floor) -> None:
    from estimators.mfb50 import validation as val

    typer.echo(
        f"validation RMSE: model {scores['model']:.3f} deg, B0 {scores['B0']:.3f} deg, "
        f"B1 {scores['B1']:.3f} deg",
        err=True,
    )
    for what, rate, limit in (
        ("out of region", rate_far, val.OUT_OF_REGION_RATE),
        ("misfire", rate_mis, val.MISFIRE_FALSE_ALARM_RATE),
    ):
        typer.echo(
            f"held-out normal cycles flagged {what}: {100 * rate:.1f} % "
            f"(stated: at most {100 * limit:g} %)",
            err=True,
        )
        if rate > limit:
            typer.echo(f"warning: the {what} flag exceeds its stated rate", err=True)
    typer.echo(f"misfire filter floor: deceleration {floor:.2e} above the median", err=True)
