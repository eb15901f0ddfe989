"""The batches of `jaxengine simulate` under a progress bar, and the summary table after them."""

import json
import os
import time

from jaxengine.cli.progress import progress_bar


def _groups(ops, pending, options):
    """`[(options, indices)]`: all pending points at `options`, or, without a `step_deg`, one
    group per step of the speed rule (`je.maps.step_groups`)."""
    import numpy as np

    from jaxengine import maps

    if "step_deg" in options:
        return [(options, pending)]
    speed = np.atleast_1d(np.asarray(ops.speed_rpm, float))
    speed = np.broadcast_to(speed, (maps.n_points(ops),))[pending]
    groups = maps.step_groups(speed, options.get("output_step_deg", 1.0))
    return [({**options, "step_deg": step}, pending[idx]) for step, idx in groups.items()]


def _timings(event: str, **values) -> None:
    """Append `{event, time, **values}` (time: s since the epoch) to the file named by
    JAXENGINE_TIMINGS: when batches were written, read by the benchmarks."""
    path = os.environ.get("JAXENGINE_TIMINGS")
    if path:
        with open(path, "a") as f:
            f.write(json.dumps({"event": event, "time": time.time(), **values}) + "\n")


def run_batches(
    spec,
    ops,
    writer,
    pending,
    *,
    n_cycles,
    seed,
    batch_size,
    sensors,
    options,
    program_dir=None,
):
    """Simulate the `pending` operating points batch by batch, each written durably while the
    next is computed; without a `step_deg` in `options`, each point at its speed's step."""
    from jaxengine import maps

    n_ops = writer.n_ops
    with progress_bar(
        "simulate", n_ops, unit="cycle", per_step=n_cycles, what="ops", done=n_ops - len(pending)
    ) as update:
        done = n_ops - len(pending)
        for opts, todo in _groups(ops, pending, options):
            for idx, res, sens in maps.iterate_batches(
                spec,
                ops,
                n_cycles=n_cycles,
                seed=seed,
                batch_size=batch_size or default_batch_size(n_cycles, len(jax_devices())),
                indices=todo,
                sensors=sensors,
                program_dir=program_dir,
                **opts,
            ):
                t = time.perf_counter()
                writer.write(idx, res, sens)
                _timings("batch_written", points=len(idx), write_s=time.perf_counter() - t)
                done += len(idx)
                update(done)
                if os.environ.get("JAXENGINE_TEST_SLOW_BATCH"):  # the kill-and-resume window
                    time.sleep(float(os.environ["JAXENGINE_TEST_SLOW_BATCH"]))
    _timings("done")


def jax_devices():
    import jax

    return jax.devices()


# Recorded cycles a batch holds: every result field of dmb-i4 is ~90 kB a cycle, so ~1.2 GB a
# batch, two in flight (one written while the next computes).
BATCH_CYCLES = 12_800


def default_batch_size(n_cycles: int, n_devices: int) -> int:
    """Points per batch without --batch-size: `BATCH_CYCLES` cycles' worth, 16 to 256 a device.

    !!! example
        ```python
        from jaxengine.cli.simulate_run import default_batch_size
        default_batch_size(50, 2), default_batch_size(100, 2), default_batch_size(20, 2)
        # (256, 128, 512)
        ```
    """
    from jaxengine import maps

    per_device = BATCH_CYCLES // max(int(n_cycles), 1) // n_devices
    return max(16, min(maps.LANES, per_device)) * n_devices


def _summary_rows(path: str):
    import h5py
    import numpy as np

    from jaxengine import io as jio

    with jio.open_file(path) as f:
        done = f["done"][:].astype(bool)
        idx = np.flatnonzero(done)
        ops = {
            k: f["ops"][k][:][idx]
            for k in ("speed_rpm", "intake_pressure_bar", "spark_advance_deg")
        }

        def get(name):
            ok = name in f["result"] and isinstance(f["result"][name], h5py.Dataset)
            return f["result"][name][:][idx] if ok else None

        imep, mfb50, pmax, misfire = (
            get(n) for n in ("imep_pa", "mfb50_deg", "pmax_pa", "misfire")
        )
    rows = []
    for j, i in enumerate(idx):
        row = [
            str(i),
            f"{ops['speed_rpm'][j]:.0f}",
            f"{ops['intake_pressure_bar'][j]:.2f}",
            f"{ops['spark_advance_deg'][j]:.1f}",
        ]
        if imep is not None:
            cyl_mean = imep[j].mean(axis=0)
            cov = (
                100 * imep[j].std(axis=0) / np.where(np.abs(cyl_mean) > 0, np.abs(cyl_mean), np.nan)
            )
            row += [f"{imep[j].mean() / 1e5:.2f}", f"{np.nanmax(cov):.1f}"]
        else:
            row += ["-", "-"]
        if mfb50 is not None:
            fired = (
                ~misfire[j].astype(bool) if misfire is not None else np.ones_like(mfb50[j], bool)
            )
            row.append(f"{mfb50[j][fired].mean():.1f}" if fired.any() else "-")
        else:
            row.append("-")
        row.append(f"{pmax[j].mean() / 1e5:.1f}" if pmax is not None else "-")
        rows.append(row)
    return rows


def print_summary(path: str, title: str, max_rows: int = 30) -> None:
    """Print one row per written operating point of the dataset at `path`, titled `title`
    (the output's name: `path` may be the temporary HDF5 file of an .mf4 or .mat output)."""
    from rich.console import Console
    from rich.table import Table

    rows = _summary_rows(path)
    table = Table(title=f"{title}: means over cycles and cylinders; COV IMEP of the worst cylinder")
    for name in (
        "op",
        "speed rpm",
        "p_int bar",
        "spark °BTDC",
        "IMEP bar",
        "COV IMEP %",
        "MFB50 °ATDC",
        "pmax bar",
    ):
        table.add_column(name, justify="right")
    for r in rows[:max_rows]:
        table.add_row(*r)
    if len(rows) > max_rows:
        table.add_row("...", f"{len(rows) - max_rows} more", "", "", "", "", "", "")
    Console(width=max(100, Console().width)).print(table)
