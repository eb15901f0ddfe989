"""`jaxengine observe` on imported real records: the observer reads each record's wheel edges,
its combustion law comes from a map identified on design recordings (`--design`, never the
records it estimates), and the per-cycle prediction file (`prediction_file`) is written.

Each `--design` file is one operating point of the map: its calibrated records' Wiebe laws
(`fit.identify_wiebe` on their pressure) averaged, at their mean speed and the intake pressure
their pressure at IVC implies. A record is observed at its own mean crank speed and at
`--intake-pressure` (default: the design's, when there is one design point).

With `--reference map` (the default) the prediction is the engine map's cycle, the mean
measured cycle of the design point nearest the records' intake pressure (B1), plus the
observer's per-cycle deviation from its own mean over the record: the map knows the mean cycle
better than the crank model does, the observer tells this cycle from the mean one. No pressure
of the observed records enters. `--reference none` gives the observer's own pressure;
`pressure_observer` holds it in either case. The summary line scores both baselines on the same
cycles: B0, the mean cycle of all design files, and B1.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from jaxengine.cli.common import plural
from jaxengine.cli.measured_data import (
    check_calibrated,
    load_measured,
    record_cycles,
    records_mean_cycle,
)


def _spec(engine: str | None):
    import jaxengine as je

    if engine is None:
        raise ValueError(
            "--engine: imported records hold the engine's geometry only; give the observer's "
            "crank model: a preset (e.g. --engine genset-196) or a twin TOML from "
            "`jaxengine fit twin`"
        )
    if engine in je.presets.names():
        return je.presets.get(engine)
    if not Path(engine).exists():
        raise ValueError(
            f"--engine {engine}: no such file or preset; give a spec TOML or one of "
            f"{je.presets.names()}"
        )
    return je.load_spec(engine)


def _design(paths, spec):
    """(the map, the design points' intake pressures (bar), their mean speed (rpm), their mean
    measured cycles [n_points, n_angles] (Pa), in the map's order)."""
    from estimators.observer.records import record_intake_pressure
    from fit.wiebe.record_map import record_wiebe_map

    if not paths:
        raise ValueError(
            "--design: imported records carry no combustion law; give --design with imported "
            "records of other recordings at the operating point (e.g. earlier repeats), from "
            "whose calibrated pressure the observer's Wiebe law is identified"
        )
    groups, means = [], []
    for path in paths:
        if not Path(path).is_file():
            raise ValueError(f"--design {path}: no such file")
        m = load_measured(path)
        if m is None:
            raise ValueError(f"--design {path}: not imported records (`jaxengine import`)")
        bad = [e for e in m[1] if e.problem]
        if bad:
            raise ValueError(
                f"--design {bad[0].name}: {bad[0].problem}; the law is identified from the "
                "calibrated pressure: re-import it calibrated or leave it out"
            )
        groups.append([e.result for e in m[1]])
        means.append(records_mean_cycle(m[1]))
    pins = np.array([record_intake_pressure(g, spec) for g in groups])
    order = np.argsort(pins)
    if np.any(np.diff(pins[order]) <= 0):
        raise ValueError(
            f"--design: two files imply the same intake pressure ({pins.tolist()} bar); give "
            "one file per operating point"
        )
    speed = float(np.mean([np.nanmean(r.mean_speed_rpm) for g in groups for r in g]))
    law = record_wiebe_map(spec, [groups[i] for i in order], [speed], pins[order])
    means = np.stack([means[i] for i in order])
    return law, pins[order], speed, means


def observe_records_file(
    data: list[Path],
    design: list[Path],
    out: Path,
    *,
    engine: str | None,
    intake_pressure: float | None,
    uncalibrated: bool,
    online: bool,
    mode: str,
    reference: str = "map",
) -> None:
    """Write the per-cycle prediction file of the observer on the records of `data`."""
    import jaxengine as je
    from estimators.observer.records import observe_records, on_the_map
    from jaxengine.cli.prediction_file import write_prediction
    from jaxengine.cli.progress import working

    entries = []
    for path in data:
        m = load_measured(path)
        if m is None:
            raise ValueError(
                f"--data {path}: not imported records; observe simulated datasets one at a time"
            )
        entries += m[1]
    if not entries:
        raise ValueError(f"--data {data[0]}: no records")
    if reference not in ("map", "none"):
        raise ValueError(f"--reference {reference}: give map or none")
    calibrated = check_calibrated(entries, uncalibrated=uncalibrated)
    spec = _spec(engine)
    with working(f"identify the law on {plural(len(design), 'design file')}"):
        law_map, pins, _, design_means = _design(design, spec)
    n_angles = int(np.shape(entries[0].result.crank_angle_deg)[0])
    if reference == "map" and design_means.shape[1] != n_angles:
        raise ValueError(
            f"--reference map: the design records have {design_means.shape[1]} crank angles per "
            f"cycle, the records {n_angles}; import both with the same --step-deg, or give "
            "--reference none"
        )
    if intake_pressure is None:
        if pins.size > 1:
            raise ValueError(
                f"--intake-pressure: the design points are at {', '.join(f'{p:.3f}' for p in pins)}"
                " bar; give the records' intake pressure (bar)"
            )
        intake_pressure = float(pins[0])
    speed = np.array([float(np.nanmean(e.result.mean_speed_rpm)) for e in entries])
    w = law_map.at(speed, np.full(speed.shape, intake_pressure))
    what = f"observe {plural(len(entries), 'record')}" + ("" if online else " (offline)")
    with working(what):
        pred = observe_records(
            spec,
            [e.result for e in entries],
            wiebe=je.Wiebe(
                start_deg=w.start_deg, duration_deg=w.duration_deg, m=w.m, energy_j=w.energy_j
            ),
            intake_pressure_bar=np.full(len(entries), intake_pressure),
            offline=not online,
            mode=mode,
        )
    b1 = design_means[int(np.argmin(np.abs(pins - intake_pressure)))]
    cols = {k: [] for k in ("true", "pred", "observer", "valid", "record")}
    theta = vol = None
    for i, (e, p) in enumerate(zip(entries, pred)):
        theta, vol, t, valid = record_cycles(e, 0, calibrated=calibrated)
        p = np.asarray(p, np.float64)
        cols["true"].append(t)
        cols["observer"].append(p)
        cols["pred"].append(p if reference == "none" else on_the_map(p, valid, b1))
        cols["valid"].append(valid)
        cols["record"].append(np.full(len(t), i))
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    fields = write_prediction(
        out,
        crank_angle_deg=theta,
        volume_m3=vol,
        pressure_true=cat["true"],
        pressure_pred=cat["pred"],
        record_valid=cat["valid"],
        record=cat["record"],
        records=[e.name for e in entries],
        attrs={
            "estimator": "observer",
            "engine": str(engine),
            "design": json.dumps([str(d) for d in design]),
            "intake_pressure_bar": float(intake_pressure),
            "offline": int(not online),
            "mode": mode,
            "reference": reference,
        },
        unit_true="Pa" if calibrated else "V",
        extra={"pressure_observer": cat["observer"]},
    )
    ok = fields["cycle_valid"].astype(bool)
    typer.echo(f"{out}: {ok.size} cycles, {int(ok.sum())} estimated")
    if calibrated and ok.any():
        typer.echo(
            _summary(
                cat["true"][ok],
                cat["pred"][ok],
                design_means.mean(0),
                b1,
                theta,
                vol,
                cat["record"][ok],
            )
        )


def _summary(true, pred, b0, b1, theta, vol, record) -> str:
    """One line: the prediction's median peak-pressure and IMEP errors and its cycle-resolved
    skill, beside B0 and B1 on the same cycles."""
    from estimators.cycle_scores import score_cycles

    s = {
        name: score_cycles(true, p, theta, vol, record)
        for name, p in (
            ("pred", pred),
            ("B0", np.broadcast_to(b0, true.shape)),
            ("B1", np.broadcast_to(b1, true.shape)),
        )
    }
    return (
        f"peak-pressure error median {100 * s['pred'].pmax_error:.1f} % (B0 "
        f"{100 * s['B0'].pmax_error:.1f} %, B1 {100 * s['B1'].pmax_error:.1f} %), IMEP "
        f"{100 * s['pred'].imep_error:.1f} % (B0 {100 * s['B0'].imep_error:.1f} %, B1 "
        f"{100 * s['B1'].imep_error:.1f} %), R2 {s['pred'].r2:.3f} (B1 {s['B1'].r2:.3f}), skill "
        f"peak {s['pred'].skill_pmax:.2f}, IMEP {s['pred'].skill_imep:.2f}"
    )
