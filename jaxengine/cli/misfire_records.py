"""The misfire verbs' data: imported records' per-cycle work proxy (`estimators.misfire.expansion`)
and verdict, and the detector's model file (TOML: the threshold, what it was learnt from and the
layout it is bound to).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np

from jaxengine.cli.measured_data import RATE_FIELDS, check_calibrated, load_measured


FORMAT = "jaxengine-misfire"
FIELDS = ("n_cylinders", "firing_angles_deg", "wheel", "engine") + RATE_FIELDS


def load_records(path: Path):
    """(entries, layout) of an imported dataset file; ValueError naming the file when it is
    another kind of data or an engine of several cylinders."""
    m = load_measured(path)
    if m is None:
        raise ValueError(
            f"--data {path}: not imported records (`jaxengine import`); the misfire detector "
            "reads a record's crank speed on its crank-angle grid"
        )
    _, entries, layout = m
    n_cyl = int(layout.get("n_cylinders", 1))
    if n_cyl != 1:
        raise ValueError(
            f"--data {path}: an engine of {n_cyl} cylinders; the expansion-stroke detector "
            "reads one cylinder's strokes (several cylinders: the segment-time detector, "
            "`estimators.segment_time_misfire`)"
        )
    return entries, layout


def record_scores(entry, *, half_width_deg: float, uncalibrated_ok: bool = False):
    """(score [n_cycles], baseline speed-drop score [n_cycles], record_valid [n_cycles]) of one
    record (`expansion_score` on its grid times)."""
    from estimators.misfire.expansion import expansion_score, speed_drop_score

    r = entry.result
    th = np.asarray(r.crank_angle_deg, np.float64)
    t = np.asarray(r.time, np.float64)
    valid = np.asarray(r.cycle_valid, bool)
    if uncalibrated_ok and entry.problem:  # the import marks uncalibrated cycles invalid
        valid = np.all(np.isfinite(t), axis=1)
    score = expansion_score(th, t, half_width_deg=half_width_deg)
    drop = speed_drop_score(th, t)
    return score, drop, valid


def record_motored(path: Path, ds, i: int) -> bool:
    """The import's verdict of record `i`: motored (no combustion in its pressure)."""
    infos = ds.meta.get("records") or []
    info = infos[i] if i < len(infos) else {}
    return bool(info.get("motored", False))


def training_scores(paths, *, half_width_deg: float):
    """(fired scores, motored scores, their baseline scores {fired, motored}, layout, record
    names) of the training files; ValueError naming the file whose layout differs from the
    first's or whose record is not calibrated."""
    from jaxengine import io

    fired, motored, base = [], [], {"fired": [], "motored": []}
    first, layout, names = None, {}, []
    for path in paths:
        if not Path(path).exists():
            raise ValueError(f"--data {path}: no such file")
        entries, lay = load_records(path)
        check_calibrated(entries, verb="train")
        if first is None:
            first, layout = path, lay
        io.check_layout(layout, lay, model=f"--data {first}", data=str(path), fields=FIELDS)
        ds = load_measured(path)[0]  # pyright: ignore[reportOptionalSubscript]
        for i, e in enumerate(entries):
            s, d, ok = record_scores(e, half_width_deg=half_width_deg)
            is_motored = record_motored(path, ds, i)
            (motored if is_motored else fired).append(s[ok])
            base["motored" if is_motored else "fired"].append(d[ok])
            names.append(e.name)
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)
    return cat(fired), cat(motored), {k: cat(v) for k, v in base.items()}, layout, names


def write_model(out: Path, *, threshold, baseline_threshold, half_width_deg, facts, layout, data):
    """Write the detector's model file (TOML) atomically (`baseline_threshold` NaN: left out).

    !!! example
        ```python
        import tempfile
        from pathlib import Path
        from jaxengine.cli.misfire_records import read_model, write_model
        path = Path(tempfile.mkdtemp()) / "misfire.toml"
        write_model(path, threshold=0.004, baseline_threshold=float("nan"), half_width_deg=45.0,
                    facts={"n_fired": 20}, layout={"wheel": "60-2"}, data=["train.h5"])
        read_model(path)["trained_for"]     # {'wheel': '60-2'}
        ```
    """
    import os

    lines = [
        f'format = "{FORMAT}"',
        "format_version = 1",
        'detector = "expansion"',
        f"threshold = {threshold!r}",
        *(
            [f"baseline_threshold = {baseline_threshold!r}"]
            if math.isfinite(baseline_threshold)
            else []
        ),
        f"half_width_deg = {float(half_width_deg)!r}",
        f"data = {json.dumps([str(p) for p in data])}",
        "",
        "[facts]",
        *(f"{k} = {json.dumps(v)}" for k, v in facts.items()),
        "",
        "[trained_for]",
        *(f"{k} = {json.dumps(v)}" for k, v in layout.items()),
    ]
    tmp = Path(str(out) + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, out)


def read_model(path: Path) -> dict:
    """The model file's table; ValueError naming the file when it is not a misfire model."""
    if not Path(path).exists():
        raise ValueError(f"--model {path}: no such file")
    try:
        model = tomllib.loads(Path(path).read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"--model {path}: not a TOML model file of `train misfire` ({e})") from e
    if model.get("format") != FORMAT:
        raise ValueError(
            f"--model {path}: format is {model.get('format')!r}, not {FORMAT!r}; give a model "
            "written by `jaxengine train misfire`"
        )
    if not math.isfinite(float(model.get("threshold", math.nan))):
        raise ValueError(f"--model {path}: no finite threshold; train it again")
    return model
