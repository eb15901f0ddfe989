"""`jaxengine observe` on imported real records: the observer reads each record's wheel edges,
its combustion law comes from a map identified on design recordings (`--design`, never the
records it estimates), and the per-cycle prediction file (`prediction_file`) is written.

Each `--design` file is one operating point of the map: its calibrated records' Wiebe laws
(`fit.identify_wiebe` on their pressure) averaged, at their mean speed and the intake pressure
their pressure at IVC implies. A record is observed at its own mean crank speed and at
`--intake-pressure` (default: the design's, when there is one design point).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from jaxengine.cli.common import plural
from jaxengine.cli.measured_data import check_calibrated, load_measured, record_cycles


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
    """(the map, the design points' intake pressures (bar), their mean speed (rpm))."""
    from estimators.observer.records import record_intake_pressure
    from fit.wiebe.record_map import record_wiebe_map

    if not paths:
        raise ValueError(
            "--design: imported records carry no combustion law; give --design with imported "
            "records of other recordings at the operating point (e.g. earlier repeats), from "
            "whose calibrated pressure the observer's Wiebe law is identified"
        )
    groups = []
    for path in paths:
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
    pins = np.array([record_intake_pressure(g, spec) for g in groups])
    order = np.argsort(pins)
    if np.any(np.diff(pins[order]) <= 0):
        raise ValueError(
            f"--design: two files imply the same intake pressure ({pins.tolist()} bar); give "
            "one file per operating point"
        )
    speed = float(np.mean([np.nanmean(r.mean_speed_rpm) for g in groups for r in g]))
    law = record_wiebe_map(spec, [groups[i] for i in order], [speed], pins[order])
    return law, pins[order], speed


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
) -> None:
    """Write the per-cycle prediction file of the observer on the records of `data`."""
    import jaxengine as je
    from estimators.observer.records import observe_records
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
    calibrated = check_calibrated(entries, uncalibrated=uncalibrated)
    spec = _spec(engine)
    with working(f"identify the law on {plural(len(design), 'design file')}"):
        law_map, pins, _ = _design(design, spec)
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
    cols = {k: [] for k in ("true", "pred", "valid", "record")}
    theta = vol = None
    for i, (e, p) in enumerate(zip(entries, pred)):
        theta, vol, t, valid = record_cycles(e, 0, calibrated=calibrated)
        cols["true"].append(t)
        cols["pred"].append(p)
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
        },
        unit_true="Pa" if calibrated else "V",
    )
    ok = fields["cycle_valid"].astype(bool)
    score = ""
    if calibrated and ok.any():
        err = np.abs(fields["pmax_pred"] - fields["pmax_true"])[ok] / fields["pmax_true"][ok]
        score = f"; peak-pressure error median {100 * np.median(err):.1f} %"
    typer.echo(f"{out}: {ok.size} cycles, {int(ok.sum())} estimated{score}")
