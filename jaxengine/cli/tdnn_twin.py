"""`jaxengine train tdnn --twin twin.toml`: training data from a calibrated twin (issue 15).

Without `--data`, regime (b): the network learns from the twin's records alone and is validated
on further twin records. With `--data`, regime (c): pretrained on the twin's records, then
fine-tuned on the real ones (`fit.tdnn.fine_tune`), validated on their last `--val-fraction`.

The twin is the spec TOML `jaxengine fit twin` writes and its report `twin.json` beside it:
the fitted fired records' laws (`fit.twin.OWN`) are the operating points the twin data spread
around (`fit.tdnn.twin_data.twin_points`). Each record's speed: `speed_rpm` in the report when
it has one, else the mean speed of the `--data` record of the same name, else `--twin-speed-rpm`.
The wheel (offset, pitch errors) is the first imported `--data` record's, else a plain 60-2.

!!! example
    ```bash
    jaxengine fit twin --data rec.h5 --engine genset-196 --out twin.toml
    jaxengine train tdnn --twin twin.toml --twin-speed-rpm 3000 --out tdnn_b.eqx   # (b)
    jaxengine train tdnn --twin twin.toml --data rec.h5 --out tdnn_c.eqx           # (c)
    ```
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def read_twin(path: Path):
    """(spec, names [m], speeds [m] rev/min or NaN, own [m, 5]) of the twin's fitted fired
    records; ValueError naming the file and the fix when it is not a twin."""
    import jaxengine as je

    if not path.exists():
        raise ValueError(f"--twin {path}: no such file; give the TOML `jaxengine fit twin` wrote.")
    try:
        spec = je.load_spec(str(path))
    except Exception as e:  # a TOML of something else: one line naming the file
        raise ValueError(f"--twin {path}: not an engine spec TOML ({e}).") from None
    report = path.with_suffix(".json")
    if not report.exists():
        raise ValueError(
            f"--twin {path}: no {report.name} beside it (the per-record report of `jaxengine fit "
            f"twin --out {path}`); the twin's operating points come from it."
        )
    try:
        rows = json.loads(report.read_text())["records"]
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"{report}: not a twin report (no 'records' list).") from None
    from fit.twin import OWN

    keep = []
    for r in rows:
        own = [r.get("own", {}).get(k) for k in OWN]
        if r.get("motored") or r.get("held_out") or any(v is None for v in own):
            continue
        keep.append((str(r.get("name", "")), float(r.get("speed_rpm") or np.nan), own))
    if not keep:
        raise ValueError(f"{report}: no fitted fired record; the twin has no operating point.")
    names, speeds, own = zip(*keep)
    return spec, list(names), np.array(speeds, float), np.array(own, float)


def _imported(data):
    from jaxengine.cli.measured_data import load_measured

    return {p: m for p in data if (m := load_measured(p)) is not None}


def check_twin_engine(path: Path, spec, imported) -> None:
    """ValueError naming the field when the twin is not of the recorded engine."""
    for p, (ds, _, _) in imported.items():
        mine, theirs = spec.geometry, ds.spec.geometry
        if spec.n_cylinders != ds.spec.n_cylinders:
            raise ValueError(
                f"--twin {path}: {spec.n_cylinders} cylinder(s), --data {p} has "
                f"{ds.spec.n_cylinders}; give the twin of the recorded engine"
            )
        for field in ("bore", "stroke"):
            a, b = float(getattr(mine, field)), float(getattr(theirs, field))
            if abs(a - b) > 1e-3 * b:
                raise ValueError(
                    f"--twin {path}: {field} {a * 1e3:.1f} mm differs from --data {p}'s "
                    f"{b * 1e3:.1f} mm; give the twin of the recorded engine "
                    f"(jaxengine fit twin --data {p})"
                )


def twin_data(twin: Path, data, *, n_records, n_cycles, speed_rpm, seed, rate_hz, cylinder):
    """(records, the twin record each was spread around, facts) of the twin."""
    from fit.tdnn.twin_data import twin_points, twin_records, wheel_of_record

    spec, names, speeds, own = read_twin(twin)
    imported = _imported(data)
    check_twin_engine(twin, spec, imported)
    entries = [e for _, es, _ in imported.values() for e in es]
    by_name = {}  # a record's file, name and file name: its mean speed (rev/min)
    for ds, es, _ in imported.values():
        infos = (ds.meta or {}).get("records") or [{}] * len(es)
        for info, e in zip(infos, es):
            rpm = float(np.nanmean(np.asarray(e.result.mean_speed_rpm)))
            for key in (info.get("file"), info.get("name")):
                if key:
                    by_name.setdefault(str(key), rpm)
                    by_name.setdefault(Path(str(key)).name, rpm)
    for i, nm in enumerate(names):
        if not np.isfinite(speeds[i]):
            hit = by_name.get(nm, by_name.get(Path(nm).name))
            speeds[i] = hit if hit is not None else np.nan if speed_rpm is None else speed_rpm
    if not np.all(np.isfinite(speeds)):
        missing = names[int(np.argmin(np.isfinite(speeds)))]
        raise ValueError(
            f"--twin {twin}: the report gives no speed for {missing}; pass --twin-speed-rpm "
            "(the recorded mean speed, rev/min) or --data with the records the twin was fitted on"
        )
    wheel = wheel_of_record(entries[0].result) if entries else None
    pts = twin_points(speeds, own, n_records, seed=seed)
    recs = twin_records(
        spec, pts, n_cycles=n_cycles, wheel=wheel, rate_hz=rate_hz, cylinder=cylinder, seed=seed
    )
    facts = {"twin": str(twin), "twin_records": n_records, "twin_cycles": n_cycles}
    return recs, [int(s) for s in pts.source], facts


def split(recs, val_fraction):
    """(learn, val): the first and the last `val_fraction` of each record."""
    learn, val = [], []
    for x, y, *_ in recs:
        n = int(round((1.0 - val_fraction) * x.size))
        learn.append((x[:n], y[:n]))
        val.append((x[n:], y[n:]))
    return learn, val


def train_on_twin(twin: Path, data, real, fit_kw: dict, *, val_fraction, twin_kw: dict):
    """Regime (b) (`real` None) or (c): (model, info, learn, val, points, facts); `real` is
    (records, points) of the `--data` files; `fit_kw` the `fit.fit_tdnn` arguments. Each
    twin record validates on its last `val_fraction`, as a real one does."""
    import fit
    from fit.tdnn.fine_tune import fine_tune_tdnn

    t_recs, t_points, facts = twin_data(twin, data, **twin_kw)
    t_learn, t_val = split(t_recs, val_fraction)
    k = int(fit_kw["config"])
    short = min(len(x) for x, _ in t_val)
    if short <= k:
        need = int(np.ceil(twin_kw["n_cycles"] * (k + 1) / short)) + 1
        raise ValueError(
            f"--twin-cycles {twin_kw['n_cycles']}: the validation part (--val-fraction "
            f"{val_fraction:g}) of a twin record has {short} samples, not more than --delays "
            f"{k}; give --twin-cycles {need} or more"
        )
    model, info = fit.fit_tdnn(t_learn, val_records=t_val, **fit_kw)
    if real is None:  # B1 on twin data: the records spread around the same twin record
        return model, info, t_learn, t_val, t_points, {**facts, "regime": "b"}
    recs, points = real
    learn, val = split(recs, val_fraction)
    steps = fit_kw.get("steps", 200)
    model, info = fine_tune_tdnn(model, learn, val_records=val, steps=steps, key=fit_kw.get("key"))
    return model, info, learn, val, points, {**facts, "regime": "c", "pretrained": "twin"}
