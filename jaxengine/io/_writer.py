"""`DatasetWriter`: write a batched run one batch at a time, durably, and resume it."""

import os
import shutil
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxengine.simulator.operating_point import OPERATING_POINT_FIELDS
from jaxengine.simulator.spec_toml import spec_to_toml

from . import _hdf5, _tree, _zarr
from ._errors import DatasetError


def spec_text(spec: Any) -> str:
    """The spec as TOML (`je.spec_to_toml`), or `""` where there is no spec."""
    if spec is None:
        return ""
    if isinstance(spec, str):
        return spec
    return spec_to_toml(spec)


def flatten_outputs(
    result: Any, sensors: dict[str, Any] | None, fields: Sequence[str] | None = None
):
    """`(arrays, classes, statics)` of a result and its sensor outputs (`result/`, `sensors/`).

    `fields` keeps only those top-level result fields (all sensor outputs are kept).
    """
    if fields is not None:
        names = set(_tree._field_names(result))
        unknown = set(fields) - names
        if unknown:
            raise ValueError(
                f"fields={sorted(unknown)} are not result fields; choose from {sorted(names)}"
            )
    arrays, classes, statics = _tree.flatten(
        result, "result", keep=None if fields is None else set(fields)
    )
    for name, out in (sensors or {}).items():
        if _tree._is_node(out):
            a, c, s = _tree.flatten(out, f"sensors/{name}")
        else:
            a, c, s = {f"sensors/{name}": np.asarray(out)}, {}, {}
        arrays.update(a)
        classes.update(c)
        statics.update(s)
    return arrays, classes, statics


def ops_arrays(ops: Any) -> dict[str, np.ndarray]:
    return {name: np.atleast_1d(np.asarray(getattr(ops, name))) for name in OPERATING_POINT_FIELDS}


class DatasetWriter:
    """Writes a run of `n_ops` operating points batch by batch into an HDF5 dataset, or a Zarr v3
    store where `path` ends in `.zarr` (chunked by the first batch's size).

    The file appears (atomically, by rename) with the first batch; each later batch is written and
    flushed before `write` returns, so a killed run keeps every finished batch; a new writer with
    `resume=True` continues it: `pending()` lists what is left.

    **Arguments:**
    - `path`: the `.h5` file, or the `.zarr` folder.
    - `spec`, `ops`: the engine and the whole `[n_ops]` operating-point batch.
    - `header`: `seed`, `n_cycles`, `engine`, `options` (simulate keywords), `meta` (anything JSON).
    - `fields`: result fields to store (default all).
    - `overwrite`: replace an existing file. `resume`: continue one made by the same run (same
      spec, operating points, seed, cycles and options, or a `DatasetError` names what differs).

    !!! example
        ```python
        import jaxengine as je
        spec = je.presets.get("dmb-i4")
        ops = je.maps.grid(speed_rpm=[1500, 3000], intake_pressure_bar=[0.5, 0.9])
        w = je.io.DatasetWriter("map.h5", spec=spec, ops=ops, header={"seed": 0, "n_cycles": 2})
        todo = w.pending()
        for idx, res, sens in je.maps.iterate_batches(spec, ops, n_cycles=2, seed=0, indices=todo):
            w.write(idx, res, sens)
        ```
    """

    def __init__(
        self,
        path: str,
        *,
        spec: Any,
        ops: Any,
        header: dict[str, Any],
        fields: Sequence[str] | None = None,
        overwrite: bool = False,
        resume: bool = False,
    ):
        self.path = os.fspath(path)
        self.spec_toml = spec_text(spec)
        self.ops = ops_arrays(ops)
        self.n_ops = len(self.ops["speed_rpm"])
        self.header = dict(header)
        self.fields = None if fields is None else tuple(fields)
        self.done = np.zeros(self.n_ops, bool)
        self.exists = False
        self.zarr = _zarr.is_zarr_path(self.path)
        if os.path.exists(self.path):
            if self.zarr:  # a folder that is not ours is neither resumed nor deleted
                _zarr.check_ours(
                    self.path, action="it is left as it is: move it or choose another --out"
                )
            if resume:
                self._check_resumable()
                self.exists = True
            elif overwrite:
                remove_dataset(self.path)
            else:
                raise DatasetError(
                    f"{self.path}: already exists; pass --overwrite to replace it "
                    "or --resume to finish it"
                )
        elif resume and os.path.exists(self.path + ".tmp"):
            # A first batch killed before its rename: nothing was kept.
            remove_dataset(self.path + ".tmp", check=False)

    def _check_resumable(self) -> None:
        if self.zarr:
            h, ops = _zarr.header_and_ops(self.path)
        else:
            with _hdf5.open_file(self.path) as f:
                h = _hdf5.read_header(f)
                ops = {k: f["ops"][k][:] for k in f["ops"]}  # pyright: ignore[reportGeneralTypeIssues]
        theirs = {k: h[k] for k in ("seed", "n_cycles", "options")}
        ours = {
            k: _hdf5.json.loads(_hdf5._json(self.header.get(k, {} if k == "options" else -1)))
            for k in theirs
        }
        for k in theirs:
            if theirs[k] != ours[k]:
                raise DatasetError(
                    f"{self.path}: cannot resume, it was made with {k}={theirs[k]} "
                    "but this run has "
                    f"{k}={ours[k]}; rerun with the same settings or pass --overwrite"
                )
        if h["spec_toml"] != self.spec_toml:
            raise DatasetError(
                f"{self.path}: cannot resume, it holds another engine spec; pass --overwrite"
            )
        for k, v in self.ops.items():
            if k not in ops or ops[k].shape != v.shape or not np.array_equal(ops[k], v):
                raise DatasetError(
                    f"{self.path}: cannot resume, its operating points differ ({k}); "
                    "rerun the same map "
                    "or pass --overwrite"
                )
        self.done = h["done"]

    def pending(self) -> np.ndarray:
        """Indices of the operating points not yet written."""
        return np.flatnonzero(~self.done)

    def write(self, indices, result: Any, sensors: dict[str, Any] | None = None) -> None:
        """Write one batch (`result` with leading axis `len(indices)`) and flush it to disk."""
        indices = np.asarray(indices)
        order = np.argsort(indices)
        try:
            arrays, classes, statics = flatten_outputs(result, sensors, self.fields)
        except _tree.UnnamedClass as e:
            raise DatasetError(f"{self.path}: cannot store {e}") from None
        if np.any(order != np.arange(len(order))):
            arrays = {p: a[order] for p, a in arrays.items()}
            indices = indices[order]
        if not self.exists:
            tmp = self.path + ".tmp"
            layout = {p: (a.shape[1:], a.dtype) for p, a in arrays.items()}
            made = dict(
                n_ops=self.n_ops,
                ops=self.ops,
                layout=layout,
                classes=classes,
                statics=statics,
                spec_toml=self.spec_toml,
                header=self.header,
            )
            if self.zarr:
                _zarr.create(tmp, **made, chunk=len(indices))
            else:
                _hdf5.create(tmp, **made)
            self._write(tmp, indices, arrays)
            os.replace(tmp, self.path)  # atomic: the file exists only once it holds a whole batch
            self.exists = True
        else:
            self._write(self.path, indices, arrays)
        self.done[indices] = True

    def _write(self, path: str, indices: np.ndarray, arrays: dict[str, np.ndarray]) -> None:
        (_zarr if self.zarr else _hdf5).write_batch(path, indices, arrays)


def remove_dataset(path: str, *, check: bool = True) -> None:
    """Delete the dataset file or jaxengine Zarr store at `path` (a folder that is not a
    jaxengine store is refused, not deleted; `check=False`: our own temporary folder).

    !!! example
        ```python
        je.io.save("old.zarr", je.io.load("run.h5"))
        je.io.remove_dataset("old.zarr")   # or an .h5 file
        ```
    """
    if os.path.isdir(path):
        if check:
            _zarr.remove(path)
        else:
            shutil.rmtree(path)
    else:
        os.remove(path)
