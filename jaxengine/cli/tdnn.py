"""CLI verbs `jaxengine train tdnn` and `jaxengine predict tdnn`.

Data files: a jaxengine dataset (`jaxengine simulate`: tooth edge times + simulated pressure, run
through the paper's pipeline), imported real records (`jaxengine import`: tooth edge times and
the calibrated pressure of each record's valid cycles, `tdnn_records`) or a record file of
uniform-time signals: HDF5 with `speed` [n_records, n] (rad/s), `pressure` [n_records, n] (Pa)
and the attribute `rate_hz` (the network rate, e.g. 10240; optional `start_s`).

!!! example
    ```bash
    jaxengine train tdnn --data train.h5 --out tdnn.eqx --delays 1000
    jaxengine train tdnn --data rec.h5 --data rec2.h5 --out tdnn.eqx --reference mean
    ```

`predict tdnn` is in `tdnn_predict`.
"""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path

import numpy as np
import typer

from jaxengine.cli.common import fail as _fail, plural
from jaxengine.cli.output import check_output


# The library's argument names in its messages, as the flags and records a user knows here.
_FLAGS = (
    (r"0\.\.n_delays-1 \((\d+)\)", r"0..\1 (below --delays)"),
    (r"\bval_records\[(\d+)\]", r"the validation part (--val-fraction) of record \1"),
    (r"\brecords\[(\d+)\]", r"the training part of record \1"),
    (r"\bn_delays\b", "--delays"),
    (r"\blead\b", "--lead"),
    (r"\bcycle_alpha\b", "--cycle-alpha"),
)


def _in_flags(msg: str) -> str:
    import re

    for pattern, flag in _FLAGS:
        msg = re.sub(pattern, flag, msg)
    return msg


def check_finite(path: Path, records, rate_hz: float) -> None:
    """ValueError naming the file, record and sample of the first NaN or inf in the records."""
    for i, (x, y, start) in enumerate(records):
        for name, a in (("speed", x), ("pressure", y)):
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                j = int(bad[0])
                raise ValueError(
                    f"{path}: record {i}: {name} is {a[j]} at sample {j} "
                    f"(t = {start + j / rate_hz:.4f} s; {plural(bad.size, 'sample')} not finite); "
                    "drop or repair those samples"
                )


def read_records(
    path: Path, *, rate_hz: float, decimation: int, cylinder: int = 0, cycle_alpha: float = 1.0
):
    """[(x, y, start_s)] at `rate_hz` from a dataset or a record file; ValueError when unusable.
    `cycle_alpha < 1` (cycle-averaged speed, `cycle_average`) needs tooth times: a dataset."""
    import h5py

    if not path.exists():
        raise ValueError(f"{path}: no such file.")
    try:
        with h5py.File(path, "r") as f:
            is_record = "speed" in f and "pressure" in f and "rate_hz" in f.attrs
            if is_record:
                rate = float(f.attrs["rate_hz"])
                x = np.atleast_2d(np.asarray(f["speed"], np.float64))
                y = np.atleast_2d(np.asarray(f["pressure"], np.float64))
                start = np.broadcast_to(np.asarray(f.attrs.get("start_s", 0.0)), (x.shape[0],))
    except OSError as e:
        raise ValueError(f"{path}: not a readable HDF5 file ({e}).") from None
    if is_record:
        if abs(rate - rate_hz) > 1e-9 * rate_hz:
            raise ValueError(
                f"{path}: records sampled at {rate:g} Hz, the model runs at {rate_hz:g} Hz; "
                "resample them or train a model at that rate."
            )
        if x.shape != y.shape:
            raise ValueError(f"{path}: speed {x.shape} and pressure {y.shape} differ in shape.")
        if cycle_alpha < 1.0:
            raise ValueError(
                f"{path}: a record file has no tooth times, so its speed cannot be cycle-averaged "
                f"(cycle_alpha {cycle_alpha:g}); give a dataset or use cycle_alpha 1."
            )
        return [(x[i], y[i], float(start[i])) for i in range(x.shape[0])]
    import jaxengine as je
    from estimators.tdnn.time_input import records_from_dataset

    ds = je.io.load(path)
    n_cyl = np.shape(ds.result.pressure)[-2] if hasattr(ds.result, "pressure") else None
    if n_cyl is not None and not 0 <= cylinder < n_cyl:
        raise ValueError(
            f"{path}: --cylinder {cylinder}: the dataset's engine has {plural(n_cyl, 'cylinder')} "
            f"(0..{n_cyl - 1})"
        )
    return records_from_dataset(
        ds,
        cylinder=cylinder,
        acquisition_rate_hz=rate_hz * decimation,
        decimation=decimation,
        cycle_alpha=cycle_alpha,
    )


AUTO_ALPHAS = (1.0, 1.0 / 16, 1.0 / 64, 0.0)


def read_all(paths, reference: str = "none", **kw):
    """The records of every file, in order, each record's nominal operating point (a dataset's
    speed, intake pressure and spark advance; a record file's and an imported record's each
    their own), and {"reference": the reference cycle or None, "layout": the imported records'}."""
    import jaxengine as je
    from jaxengine.cli.tdnn_records import measured_training

    measured, ref, layout = measured_training(paths, reference=reference, **kw)
    recs, points = [], []
    for path in paths:
        r = measured[path] if path in measured else read_records(path, **kw)
        check_finite(path, r, kw["rate_hz"])
        recs += r
        if is_record_file(path) or path in measured:
            points += [(str(path), i) for i in range(len(r))]
        else:
            o = je.io.load(path).ops
            n = len(r)
            cols = [np.broadcast_to(np.asarray(getattr(o, k), float), (n,)) for k in _OPS]
            points += [tuple(round(float(c[i]), 4) for c in cols) for i in range(n)]
    return recs, points, {"reference": ref, "layout": layout}


_OPS = ("speed_rpm", "intake_pressure_bar", "spark_advance_deg")


def check_same_layout(paths) -> None:
    """ValueError naming the file and the field when the datasets are not of one engine and
    wheel (record files know no layout: nothing to compare)."""
    from jaxengine import io as jio

    first, seen = None, {}
    for path in paths:
        if is_record_file(path):
            continue
        lay = jio.read_layout(path)
        if first is None:
            first, seen = path, lay
            continue
        for field in jio.LAYOUT_FIELDS:
            if field in seen and field in lay and seen[field] != lay[field]:
                raise ValueError(
                    f"--data {path}: {field} {lay[field]} differs from {first}'s "
                    f"{seen[field]}; train one model per engine and wheel"
                )


def _split(recs, val_fraction):
    learn, val = [], []
    for x, y, _ in recs:
        n = int(round((1.0 - val_fraction) * x.size))
        learn.append((x[:n], y[:n]))
        val.append((x[n:], y[n:]))
    return learn, val


def _parse_alpha(text: str):
    if text == "auto":
        return None
    try:
        a = float(text)
    except ValueError:
        a = -1.0
    if not 0.0 <= a <= 1.0:
        raise ValueError(f"--cycle-alpha must be 'auto' or a number in [0, 1], got {text!r}.")
    return a


def is_record_file(path: Path) -> bool:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return "speed" in f and "pressure" in f and "rate_hz" in f.attrs
    except OSError:  # not HDF5: a dataset of another format (MDF4, .mat)
        return False


def train_tdnn(
    data: list[Path] = typer.Option(
        None, "--data", help="training data (.h5 dataset or record file); repeat for several."
    ),
    out: Path = typer.Option(..., "--out", help="model file to write (e.g. tdnn.eqx)."),
    delays: int = typer.Option(
        1000, help="K, delays in samples at the network rate (1000 = 98 ms)."
    ),
    hidden: int = typer.Option(1, help="hidden units (1: paper 001's single-layer TDNN)."),
    lead: int = typer.Option(0, help="look-ahead samples (0: causal, as the paper)."),
    activation: str = typer.Option("tanh", help="tanh, identity, softplus or sigmoid."),
    steps: int = typer.Option(200, help="gradient steps after the least-squares start."),
    peak_weight: float = typer.Option(
        0.0, help="weight of the peaks in the loss (0: MSE; 1 undoes the Pmax under-estimate)."
    ),
    val_fraction: float = typer.Option(0.1, help="last fraction of each record for validation."),
    rate: float = typer.Option(10240.0, help="network sample rate, Hz (acquisition / 5)."),
    cylinder: int = typer.Option(0, help="cylinder whose pressure is the target (0-based)."),
    reference: str = typer.Option(
        "none",
        help="none; mean: the network learns each cycle's deviation from the mean cycle of "
        "the training records (B0); map: from each --data file's own mean cycle (one file, one "
        "operating point; predict with --reference). Imported records only; binds the model to "
        "their grid.",
    ),
    cycle_alpha: str = typer.Option(
        "auto",
        help="weight of the newest cycle in the per-tooth speed average (1: raw speed, the "
        "paper's; 0: mean of all cycles so far); auto: 1, 1/16, 1/64 or 0, best on validation "
        "(datasets only; record files use 1).",
    ),
    twin: Path = typer.Option(
        None,
        "--twin",
        help="a calibrated twin (`jaxengine fit twin` TOML, its .json beside): without --data "
        "train on its records alone; with --data pretrain on them, fine-tune on the data.",
    ),
    twin_records: int = typer.Option(60, help="records simulated from the --twin."),
    twin_cycles: int = typer.Option(
        30, help="cycles per --twin record (its last --val-fraction validates)."
    ),
    twin_speed_rpm: float = typer.Option(
        None, help="speed (rev/min) of the --twin's records where neither it nor --data says."
    ),
    seed: int = typer.Option(0, help="PRNG seed."),
    strict: bool = typer.Option(
        False, "--strict", help="fail (exit 1, nothing written) when the model does not beat B1."
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing --out."),
):
    """Train a TDNN (paper 001) from crank speed to cylinder pressure.

    The validation R2 (last `--val-fraction` of each record) is printed beside B0's (the mean
    cycle of all training records) and B1's (of the same operating point's); a model that does
    not beat B1 is saved with a warning, or refused with `--strict`.

    Example: `jaxengine train tdnn --data a.h5 --data b.h5 --out tdnn.eqx --delays 1000`
    """
    import jax

    import fit
    from estimators.tdnn.model_file import save_tdnn
    from jaxengine.cli.progress import progress_bar

    try:
        check_output(out, overwrite)
    except ValueError as e:
        _fail(str(e))
    if not 0.0 < val_fraction < 0.5:
        _fail(f"--val-fraction must be in (0, 0.5), got {val_fraction}.")
    data = list(data or [])
    if twin is None and not data:
        _fail("--data: give training data (or --twin twin.toml to train on a twin's records).")
    try:
        alpha = _parse_alpha(cycle_alpha)
        for path in data:
            if not path.exists():
                raise ValueError(f"--data {path}: no such file.")
        check_same_layout(data)
        kw = dict(rate_hz=rate, decimation=5, cylinder=cylinder)
        recs, points, extra = read_all(data, reference, **kw)
        facts = {}
        if twin is not None:
            if reference != "none":
                raise ValueError("--reference: a --twin model learns the pressure itself; use none")
            from jaxengine.cli.tdnn_twin import train_on_twin

            typer.echo(f"simulating {twin_records} records of the twin {twin} ...", err=True)
            fit_kw = dict(config=delays, hidden=hidden, lead=lead, activation=activation)
            fit_kw.update(rate_hz=rate, steps=steps, peak_weight=peak_weight)
            twin_kw = dict(n_records=twin_records, n_cycles=twin_cycles, seed=seed)
            twin_kw.update(speed_rpm=twin_speed_rpm, rate_hz=rate, cylinder=cylinder)
            model, info, learn, val, points, facts = train_on_twin(
                twin,
                data,
                (recs, points) if data else None,
                dict(fit_kw, key=jax.random.key(seed)),
                val_fraction=val_fraction,
                twin_kw=twin_kw,
            )
            alpha = 1.0
        else:
            if alpha is None:  # auto: least squares at K for each conditioning, best on validation
                is_dataset = not any(is_record_file(p) for p in data)
                alpha, best, chosen = 1.0, -np.inf, recs
                for a in AUTO_ALPHAS if is_dataset else (1.0,):
                    r = recs if a == 1.0 else read_all(data, reference, cycle_alpha=a, **kw)[0]
                    lv = _split(r, val_fraction)
                    _, inf = fit.fit_tdnn(lv[0], delays, val_records=lv[1], steps=0, rate_hz=rate)
                    typer.echo(f"cycle_alpha {a:g}: validation R2 {inf.val_r2:.4f}", err=True)
                    if inf.val_r2 > best:
                        alpha, best, chosen = a, inf.val_r2, r
                recs = chosen
            elif alpha < 1.0:
                recs = read_all(data, reference, cycle_alpha=alpha, **kw)[0]
            learn, val = _split(recs, val_fraction)
            typer.echo(
                f"{len(recs)} record(s), {sum(r[0].size for r in recs) / rate:.1f} s at "
                f"{rate:g} Hz; least squares for K = {delays} ...",
                err=True,
            )
            # steps = 0: least squares only, no steps to show
            bar = progress_bar(f"TDNN K={delays}", unit="step") if steps > 0 else nullcontext()
            with bar as update:
                model, info = fit.fit_tdnn(
                    learn,
                    delays,
                    val_records=val,
                    hidden=hidden,
                    lead=lead,
                    activation=activation,
                    rate_hz=rate,
                    steps=steps,
                    peak_weight=peak_weight,
                    cycle_alpha=alpha,
                    key=jax.random.key(seed),
                    progress=update,
                )
    except ValueError as e:
        _fail(_in_flags(str(e)))
    typer.echo(
        f"validation R2: least squares {info.val_r2_least_squares:.4f}, final {info.val_r2:.4f} "
        f"(kept the {info.kept.replace('_', ' ')} model; cycle_alpha {alpha:g})",
        err=True,
    )
    from estimators.tdnn.validation import validation_r2

    scores = validation_r2(model, learn, val, points)
    typer.echo(
        f"validation R2: TDNN {scores['model']:.4f}, B0 {scores['B0']:.4f} (mean cycle), "
        f"B1 {scores['B1']:.4f} (mean cycle of the operating point)",
        err=True,
    )
    if not scores["model"] > scores["B1"]:
        msg = (
            f"the TDNN (validation R2 {scores['model']:.4f}) does not beat B1, the mean cycle "
            f"of its operating point ({scores['B1']:.4f})"
        )
        if strict:
            _fail(msg + "; nothing written (more data, another --delays or --steps)")
        typer.echo(f"warning: {msg}; --strict refuses such a model", err=True)
    meta = {"data": [str(p) for p in data], "val_r2": info.val_r2, "ridge": info.ridge}
    meta.update(kept=info.kept, val_r2_baselines={"B0": scores["B0"], "B1": scores["B1"]})
    meta.update(facts)
    trained_for = extra["layout"] or (data[0] if data else None)
    if extra["reference"] is not None:  # predict adds it back: the same cycle on the same grid
        meta["reference_cycle_pa"] = [float(v) for v in extra["reference"]]
    if reference != "none":  # map: predict adds the --reference file's mean cycle
        meta["reference"] = reference
        trained_for = {**extra["layout"], "reference_cycle": reference}
    save_tdnn(out, model, meta=meta, trained_for=trained_for)
    typer.echo(f"wrote {out}")
