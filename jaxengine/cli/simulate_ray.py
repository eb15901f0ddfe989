"""`jaxengine simulate --ray`: the batches of `run_batches` as Ray tasks, under the same bar, and
the summary of a Zarr store."""

import importlib
import json
import os
import threading
import time

import typer

from jaxengine.cli.common import CliError
from jaxengine.cli.progress import progress_bar
from jaxengine.cli.simulate_run import default_batch_size, jax_devices


def _timings(event: str, **values) -> None:
    """As `run_batches` logs them: `{event, time, **values}` lines in $JAXENGINE_TIMINGS."""
    path = os.environ.get("JAXENGINE_TIMINGS")
    if path:
        with open(path, "a") as f:
            f.write(json.dumps({"event": event, "time": time.time(), **values}) + "\n")


def check_store_out(path, overwrite: bool = True):
    """`check_output` for a Zarr store: its folder writable, an existing one ours (never a
    foreign folder resumed or replaced)."""
    from pathlib import Path

    from jaxengine import io as jio

    path = Path(path)
    if path.exists() and not jio.is_zarr_dataset(str(path)):
        what = "a folder" if path.is_dir() else "a file"
        raise CliError(
            f"--out {path}: {what} but not a jaxengine Zarr store; it is left as it is: move it "
            "or choose another --out"
        )
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise CliError(f"--out {path}: the folder {folder} does not exist; create it first")
    if not os.access(folder, os.W_OK):
        raise CliError(f"--out {path}: the folder {folder} is not writable")
    return path


def plan_batches(ops, pending, *, n_cycles, batch_size, options):
    """`[(options, indices)]`: the batches `run_batches` runs, in its order (the same points in
    each, so each task runs the program a single process runs, to the bit).

    !!! example
        ```python
        from jaxengine.cli.simulate_ray import plan_batches
        ops = je.maps.grid(speed_rpm=[1500.0, 3000.0])
        plan_batches(ops, np.arange(2), n_cycles=2, batch_size=1, options={"step_deg": 1.0})
        # [({'step_deg': 1.0}, array([0])), ({'step_deg': 1.0}, array([1]))]
        ```
    """
    import numpy as np

    from jaxengine.cli import simulate_run

    bs = batch_size or default_batch_size(n_cycles, len(jax_devices()))
    out = []
    for opts, todo in simulate_run._groups(ops, np.asarray(pending), options):
        todo = np.sort(np.asarray(todo, int))
        size = min(int(bs), max(len(todo), 1))
        out += [(opts, todo[i : i + size]) for i in range(0, len(todo), size)]
    return out


def run_ray_batches(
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
    address=None,
):
    """`run_batches` on the Ray cluster at `address` ("local": started here), each batch written
    here as it arrives."""
    from jaxengine import cluster

    if writer.zarr:  # zarr imports (a second or two) while the first batch computes
        threading.Thread(target=importlib.import_module, args=("zarr",), daemon=True).start()
    n_ops = writer.n_ops
    batches = plan_batches(ops, pending, n_cycles=n_cycles, batch_size=batch_size, options=options)
    with progress_bar(
        "simulate", n_ops, unit="cycle", per_step=n_cycles, what="ops", done=n_ops - len(pending)
    ) as update:
        done = [n_ops - len(pending)]

        def write(idx, res, sens):
            t = time.perf_counter()
            writer.write(idx, res, sens)
            _timings("batch_written", points=len(idx), write_s=time.perf_counter() - t)
            done[0] += len(idx)
            update(done[0])

        try:
            n_tasks = cluster.run_on_ray(
                spec,
                ops,
                batches,
                write,
                n_cycles=n_cycles,
                seed=seed,
                sensors=sensors,
                program_dir=None if program_dir is None else str(program_dir),
                address=address,
                log=lambda s: typer.echo(s, err=True),
                on_event=_timings,
                stop_behind=True,  # Ray stops while the summary is read and printed
            )
        except cluster.ClusterError as e:
            raise CliError(str(e)) from None
    _timings("done", tasks=n_tasks)


def print_store_summary(path: str, title: str, max_rows: int = 30) -> None:
    """The summary table of `print_summary` for a Zarr store, reading only the fields it shows."""
    import numpy as np
    import zarr
    from rich.console import Console
    from rich.table import Table

    root = zarr.open_group(path, mode="r", use_consolidated=False)
    idx = np.flatnonzero(np.asarray(root["done"][...]))[:max_rows]
    n_done = int(np.asarray(root["done"][...]).sum())
    op = lambda name: np.asarray(root[f"ops/{name}"].oindex[idx])
    get = lambda n: np.asarray(root[f"result/{n}"].oindex[idx]) if f"result/{n}" in root else None
    imep, mfb50, pmax, misfire = (get(n) for n in ("imep_pa", "mfb50_deg", "pmax_pa", "misfire"))
    speed, p_int, spark = op("speed_rpm"), op("intake_pressure_bar"), op("spark_advance_deg")
    table = Table(title=f"{title}: means over cycles and cylinders; COV IMEP of the worst cylinder")
    for name in ("op", "speed rpm", "p_int bar", "spark °BTDC", "IMEP bar", "COV IMEP %"):
        table.add_column(name, justify="right")
    for name in ("MFB50 °ATDC", "pmax bar"):
        table.add_column(name, justify="right")
    for j, i in enumerate(idx):
        row = [str(i), f"{speed[j]:.0f}", f"{p_int[j]:.2f}", f"{spark[j]:.1f}"]
        if imep is not None:
            m = np.abs(imep[j].mean(axis=0))
            cov = 100 * imep[j].std(axis=0) / np.where(m > 0, m, np.nan)
            row += [f"{imep[j].mean() / 1e5:.2f}", f"{np.nanmax(cov):.1f}"]
        else:
            row += ["-", "-"]
        if mfb50 is not None:
            fired = np.ones_like(mfb50[j], bool) if misfire is None else ~misfire[j].astype(bool)
            row.append(f"{mfb50[j][fired].mean():.1f}" if fired.any() else "-")
        else:
            row.append("-")
        row.append(f"{pmax[j].mean() / 1e5:.1f}" if pmax is not None else "-")
        table.add_row(*row)
    if n_done > max_rows:
        table.add_row("...", f"{n_done - max_rows} more", "", "", "", "", "", "")
    Console(width=max(100, Console().width)).print(table)
