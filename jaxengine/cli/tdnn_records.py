"""The TDNN verbs' data on the crank-angle grid: imported real records (training stretches through
`estimators.tdnn.measured_input`, with an optional reference cycle) and the network's prediction
put back on each cycle's grid, for imported records and simulated datasets alike.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxengine.cli.common import plural
from jaxengine.cli.measured_data import (
    GRID_FIELDS,
    RATE_FIELDS,
    check_calibrated,
    load_measured,
    record_cycles,
    records_mean_cycle,
    reference_entries,
)


REFERENCES = ("none", "mean", "map")
"""`--reference`: none (the network learns the pressure), mean (the mean cycle of the training
records, B0: the network learns each cycle's deviation from it) or map (each --data file one
operating point: the deviation from that file's mean cycle, B1; `predict tdnn --reference`
gives the test's)."""


def measured_training(
    paths, *, cylinder=0, rate_hz=10240.0, decimation=5, cycle_alpha=1.0, reference="none"
):
    """{path: [(x, y, start_s)]} of the imported datasets among `paths` (each record's valid
    stretches), the reference cycle (Pa [n_angles], or None) and their common layout.

    ValueError naming the record whose TDC or gain was not calibrated, or the file and the field
    when the files are not of one engine, wheel, recording rate and grid."""
    from estimators.tdnn.measured_input import measured_records
    from jaxengine import io

    loaded = {p: m for p in paths if (m := load_measured(p)) is not None}
    if reference not in REFERENCES:
        raise ValueError(f"--reference must be one of {', '.join(REFERENCES)}, got {reference!r}")
    if reference != "none" and len(loaded) < len(paths):
        other = next(p for p in paths if p not in loaded)
        raise ValueError(
            f"--data {other}: --reference {reference} needs imported records (`jaxengine "
            "import`) for every --data; drop the option or that file"
        )
    first, layout = None, {}
    for path, (_, entries, lay) in loaded.items():
        check_calibrated(entries, verb="train")
        if first is None:
            first, layout = path, lay
        fields = io.LAYOUT_FIELDS + RATE_FIELDS + GRID_FIELDS
        io.check_layout(layout, lay, model=f"--data {first}", data=str(path), fields=fields)
    ref = None
    if reference == "mean" and loaded:
        ref = records_mean_cycle([e for _, es, _ in loaded.values() for e in es], cylinder)
    pattern = layout.get("wheel") or "60-2"
    out = {}
    for path, (_, entries, _) in loaded.items():
        if reference == "map":  # this file's operating point: its own mean cycle
            ref = records_mean_cycle(entries, cylinder)
        recs = []
        for e in entries:
            record_cycles(e, cylinder)  # the cylinder exists
            recs += measured_records(
                e.result,
                cylinder=cylinder,
                pattern=pattern,
                rate_hz=rate_hz,
                decimation=decimation,
                cycle_alpha=cycle_alpha,
                reference=ref,
            )
        if not recs:
            raise ValueError(
                f"--data {path}: no stretch of valid cycles of 2048 samples at {rate_hz:g} Hz; "
                "give longer records"
            )
        out[path] = recs
    return out, (None if reference == "map" else ref), layout


def reference_cycle(paths, cylinder: int = 0) -> np.ndarray:
    """`predict tdnn --reference`: the mean calibrated cycle (Pa, [n_angles]) of the imported
    records of `paths` (the test's operating point); ValueError naming the file.

    !!! example
        ```python
        import os, tempfile, jaxengine as je
        from jaxengine.cli.tdnn_records import reference_cycle
        from jaxengine.recording import import_recordings, records_dataset, synthetic_recording
        spec = je.presets.get("si-1cyl")
        d = tempfile.mkdtemp()
        synthetic_recording(spec, path=os.path.join(d, "run.txt"), duration_s=0.4)
        done, _ = import_recordings([os.path.join(d, "run.txt")], spec)
        je.io.save(os.path.join(d, "ref.h5"), records_dataset(done, spec))
        reference_cycle([os.path.join(d, "ref.h5")]).shape     # (1440,)
        ```
    """
    return records_mean_cycle(reference_entries(paths), cylinder)


def check_model_layout(model_path, trained: dict, found: dict, *, data: str) -> None:
    """ValueError naming the field when `data` is not of the engine, wheel and recording rate
    the model was trained on (and its crank-angle grid, for a model with a reference cycle)."""
    from jaxengine import io

    fields = io.LAYOUT_FIELDS + RATE_FIELDS
    if "reference_cycle" in trained:
        fields += GRID_FIELDS
    io.check_layout(trained, found, model=str(model_path), data=data, fields=fields)


def _on_grid(model, x, grid_times):
    """The network's pressure (Pa) at `grid_times` (s) from the speed signal `x`."""
    values = np.asarray(x.values)
    ok = np.isfinite(values)
    if not ok.any():
        return np.full(grid_times.shape, np.nan)
    first = int(np.argmax(ok))
    last = len(ok) - int(np.argmax(ok[::-1]))
    values = values[first:last]
    if len(values) < model.n_delays:
        return np.full(grid_times.shape, np.nan)
    yhat = np.asarray(model(values))
    times = float(x.start_s) + (first + model.offset + np.arange(len(yhat))) / x.rate_hz
    return np.interp(grid_times, times, yhat, left=np.nan, right=np.nan)


def simulated_cycles(model, ds, path: Path, cylinder: int):
    """[(name, theta, volume, p_true, p_pred, valid)] of a simulated dataset, one per operating
    point: the network's pressure on each cycle's crank-angle grid of `cylinder`."""
    import jax

    import jaxengine as je
    from estimators.tdnn.time_input import speed_signal

    if "wheel" not in ds.sensors:
        raise ValueError(
            f"{path}: no 'wheel' sensor (tooth edge times); simulate without --no-sensors"
        )
    res = ds.result
    for name in ("pressure", "time", "cycle_duration_s", "volume"):
        if getattr(res, name, None) is None:
            raise ValueError(f"{path}: the result has no {name!r}; simulate with all fields")
    n_cyl = int(np.shape(res.pressure)[2])
    if not 0 <= cylinder < n_cyl:
        raise ValueError(
            f"--cylinder {cylinder}: {path}'s engine has {plural(n_cyl, 'cylinder')} "
            f"(0..{n_cyl - 1})"
        )
    out = []
    for i in range(ds.n_ops):
        r = jax.tree.map(lambda a, i=i: np.asarray(a)[i], res)
        x = speed_signal(
            ds.sensors["wheel"].tooth_time[i],
            acquisition_rate_hz=model.rate_hz * model.decimation,
            decimation=model.decimation,
            cycle_alpha=model.cycle_alpha,
        )
        theta = np.asarray(r.crank_angle_deg, np.float64)
        n_c = int(np.shape(r.time)[0])
        t1 = np.asarray(je.simulator.continuous_time(r.time, r.cycle_duration_s, float64=True))
        a1 = (theta[None, :] + 720.0 * np.arange(n_c)[:, None]).ravel()
        phase = float(np.asarray(r.cylinder_phase_deg)[cylinder])
        t = np.interp(theta[None, :] + phase + 720.0 * np.arange(n_c)[:, None], a1, t1)
        t[(theta[None, :] + phase + 720.0 * np.arange(n_c)[:, None]) > a1[-1]] = np.nan
        p_true = np.asarray(r.pressure, np.float64)[:, cylinder]
        vol = np.asarray(r.volume, np.float64).reshape(-1, theta.size)
        vol = vol[min(cylinder, vol.shape[0] - 1)]
        p_pred = _on_grid(model, x, t)
        valid = np.ones(n_c, bool)
        out.append((f"{path} operating point {i}", theta, vol, p_true, p_pred, valid))
    return out


def measured_cycles(
    model, entries, cylinder: int, *, calibrated: bool, pattern="60-2", reference=None
):
    """[(name, theta, volume, p_true, p_pred, valid)] of imported records: the network's
    pressure on each cycle's grid (`predict_measured`; `p_true` in V when not `calibrated`)."""
    from estimators.tdnn.measured_input import predict_measured

    out = []
    for e in entries:
        theta, vol, p_true, valid = record_cycles(e, cylinder, calibrated=calibrated)
        p_pred = predict_measured(model, e.result, pattern=pattern, reference=reference)
        out.append((e.name, theta, vol, p_true, p_pred, valid))
    return out
