"""`load` and `save`: one entry point for every format (HDF5, Zarr, MDF4, MATLAB)."""

import os
from typing import Any

import equinox as eqx
import numpy as np

from jaxengine.simulator.operating_point import OperatingPoint
from jaxengine.simulator.spec_toml import spec_from_toml

from . import _hdf5, _tree, _zarr
from ._dataset import Dataset, with_record_views
from ._errors import DatasetError
from ._version import JAXENGINE_VERSION, reading_advice
from ._writer import DatasetWriter, flatten_outputs, remove_dataset, spec_text


FORMATS = {
    "h5": (".h5", ".hdf5"),
    "zarr": _zarr.EXTENSIONS,
    "mdf": (".mf4", ".mdf"),
    "mat": (".mat",),
}
_MAGIC = {"h5": _hdf5.MAGIC, "mdf": b"MDF     ", "mat": b"MATLAB 5.0 MAT-file"}


def format_of(path: str, format: str | None = None) -> str:
    """The format named by `format`, or else by the file's extension (`.h5`, `.zarr`, `.mf4`,
    `.mat`)."""
    if format is not None:
        if format not in FORMATS:
            raise DatasetError(f"format '{format}' is not one of {', '.join(FORMATS)}")
        return format
    ext = os.path.splitext(path)[1].lower()
    for name, exts in FORMATS.items():
        if ext in exts:
            return name
    raise DatasetError(
        f"{path}: unknown extension '{ext}'; use .h5, .zarr, .mf4 or .mat, or give the format"
    )


def detect_format(path: str) -> str:
    """The format of the file at `path` ("h5", "mdf", "mat", told by its first bytes; "zarr": a
    folder holding `zarr.json`).

    **Raises:** `DatasetError` naming the file when it is missing, empty or foreign.
    """
    if not os.path.exists(path):
        raise DatasetError(f"{path}: no such file")
    if os.path.isdir(path):
        if os.path.isfile(os.path.join(path, "zarr.json")):
            return "zarr"
        raise DatasetError(f"{path}: is a directory, not a dataset file nor a Zarr store")
    try:
        with open(path, "rb") as fh:
            head = fh.read(32)
    except OSError as e:
        raise DatasetError(f"{path}: cannot be read ({e.strerror})") from None
    for name, magic in _MAGIC.items():
        if head.startswith(magic):
            return name
    if not head:
        raise DatasetError(
            f"{path}: is empty, not a dataset (a run killed before its first batch?)"
        )
    raise DatasetError(f"{path}: not a jaxengine dataset (neither HDF5, MDF4 nor MATLAB .mat)")


def _spec(toml: str):
    if not toml:
        return None
    try:
        return spec_from_toml(toml)
    except Exception:  # an older or newer spec layout: keep the data, the text stays in meta
        return None


def assemble(
    header: dict[str, Any],
    ops: dict[str, np.ndarray],
    arrays: dict[str, np.ndarray],
    *,
    path: str = "dataset",
) -> Dataset:
    """Build a `Dataset` from a reader's `(header, ops, arrays)` of the file `path`.

    **Raises:** `DatasetError` naming the file, the node and the class or field, for a class this
    jaxengine does not know, a field its class has not, or a required field the file lacks.
    """
    try:
        return _assemble(header, ops, arrays)
    except _tree.UnreadableNode as e:
        if e.unknown_class:
            same = "if a package registers it (je.io.register_class), import that package first"
        else:
            same = "the file is damaged or was edited; write it again"
        advice = reading_advice(str(header.get("jaxengine_version", "")), same=same)
        ours = f"this is jaxengine {JAXENGINE_VERSION}"
        raise DatasetError(f"{path}: {e} ({ours}); {advice}") from None


def _assemble(header, ops, arrays) -> Dataset:
    classes, statics = header.pop("classes"), header.pop("statics")
    op = OperatingPoint(
        **{k: v for k, v in ops.items() if k in OperatingPoint.__dataclass_fields__}
    )
    res_arrays = {p.split("/", 1)[1]: a for p, a in arrays.items() if p.startswith("result/")}
    res_classes = {
        k[len("result/") :] if k != "result" else "": v
        for k, v in classes.items()
        if k.split("/")[0] == "result"
    }
    res_statics = {k.split("/", 1)[1]: v for k, v in statics.items() if k.startswith("result/")}
    result = _tree.unflatten(res_arrays, res_classes, res_statics, "result")
    sensors = {}
    names = sorted({p.split("/")[1] for p in arrays if p.startswith("sensors/")})
    for name in names:
        pre = f"sensors/{name}"
        if pre in arrays:  # a sensor that gave a bare array
            sensors[name] = arrays[pre]
            continue
        sub = lambda d: {
            k[len(pre) + 1 :] if k != pre else "": v
            for k, v in d.items()
            if k == pre or k.startswith(pre + "/")
        }
        sensors[name] = _tree.unflatten(sub(arrays), sub(classes), sub(statics), pre)
    header.pop("done", None)
    return Dataset(
        ops=op,
        result=result,
        sensors=sensors,
        spec=_spec(header.get("spec_toml", "")),
        meta=with_record_views(header, sensors),
    )


def load(path: str | os.PathLike, *, ops=None) -> Dataset:
    """Read a dataset file (HDF5, MDF4 or .mat, told apart by their first bytes) or Zarr store.

    **Arguments:**
    - `path`: the file.
    - `ops`: only these operating points (an int, slice or index array into the run's operating
      points; HDF5 reads just those from disk).

    **Returns:** a [`je.io.Dataset`][]. A run that was interrupted loads with the operating points
    it finished; `meta["complete"]` is False and `meta["op_index"]` says which they are.

    **Raises:** `je.io.DatasetError`, one line naming the file and what is wrong, for a missing,
    unreadable, truncated or foreign file, one of a newer format version, or one that holds a class
    or lacks a field this jaxengine cannot rebuild (the message says which jaxengine can).

    !!! example
        ```python
        ds = je.io.load("run.h5")
        ds.result.pressure.shape   # (n_ops, n_cycles, n_cyl, n_samples)
        ```
    """
    path = os.fspath(path)
    kind = detect_format(path)
    partial = kind in ("h5", "zarr")  # formats that read only the chosen points
    if kind == "h5":
        header, op_arrays, arrays = _hdf5.read(path, ops=ops)
    elif kind == "zarr":
        header, op_arrays, arrays = _zarr.read(path, ops=ops)
    elif kind == "mdf":
        from . import _mdf

        header, op_arrays, arrays = _mdf.read(path)
    else:
        from . import _mat

        header, op_arrays, arrays = _mat.read(path)
    ds = assemble(header, op_arrays, arrays, path=path)
    if not partial and ops is not None:
        ds = ds.select(np.arange(ds.n_ops)[ops])
    records = ds.meta.get("records")
    if partial and ops is not None and isinstance(records, list):
        # HDF5 read only the chosen entries; the per-recording metadata follows them.
        picked = np.arange(len(records))[ops]
        ds = eqx.tree_at(
            lambda d: d.meta,
            ds,
            {**ds.meta, "records": [records[i] for i in np.atleast_1d(picked)]},
        )
    return ds


def save(
    path: str | os.PathLike, ds: Dataset, *, format: str | None = None, overwrite: bool = False
) -> None:
    """Write a `Dataset` (e.g. from `je.io.load`, or built from a batch of results) to a file.

    **Arguments:**
    - `path`: the file; its extension picks the format unless `format` ("h5", "zarr", "mdf",
      "mat") does.
    - `ds`: `je.io.Dataset(ops=ops, result=batch, sensors={}, spec=spec, meta={"seed": 0})`.
    - `overwrite`: replace an existing file (otherwise `DatasetError`).

    !!! example
        ```python
        import jax, jaxengine as je
        spec = je.presets.get("si-1cyl")
        ops = je.maps.grid(speed_rpm=[1500.0, 3000.0])
        batch = jax.vmap(lambda o: je.simulate(spec, o, n_cycles=2, key=jax.random.key(0)))(ops)
        ds = je.io.Dataset(ops=ops, result=batch, sensors={}, spec=spec, meta={"seed": 0})
        je.io.save("run.mf4", ds)
        ```
    """
    path = os.fspath(path)
    kind = format_of(path, format)
    if os.path.exists(path) and not overwrite:
        raise DatasetError(
            f"{path}: already exists; pass overwrite=True (--overwrite) to replace it"
        )
    meta = dict(ds.meta)
    header = {
        "seed": meta.pop("seed", -1),
        "n_cycles": meta.pop("n_cycles", -1),
        "engine": meta.pop("engine", ""),
        "options": meta.pop("options", {}),
    }
    toml = spec_text(ds.spec) if ds.spec is not None else meta.get("spec_toml", "")
    for k in (
        "format",
        "format_version",
        "jaxengine_version",
        "created_utc",
        "n_ops_total",
        "classes",
        "statics",
        "spec_toml",
        "done",
        "complete",
        "op_index",
        "calibration",
    ):
        meta.pop(k, None)
    header["meta"] = meta
    if kind in ("h5", "zarr"):
        tmp = path + ".part" + (".zarr" if kind == "zarr" else "")
        if os.path.exists(tmp):
            remove_dataset(tmp, check=False)
        w = DatasetWriter(tmp, spec=toml, ops=ds.ops, header=header)
        w.write(np.arange(ds.n_ops), ds.result, ds.sensors)
        if os.path.exists(path):  # a folder is not replaced by a rename, and a foreign one never
            remove_dataset(path)
        os.replace(tmp, path)
        return
    try:
        arrays, classes, statics = flatten_outputs(ds.result, ds.sensors)
    except _tree.UnnamedClass as e:
        raise DatasetError(f"{path}: cannot store {e}") from None
    ops = {
        k: np.atleast_1d(np.asarray(getattr(ds.ops, k)))
        for k in OperatingPoint.__dataclass_fields__
    }
    if kind == "mdf":
        from . import _mdf as writer
    else:
        from . import _mat as writer
    writer.write(
        path,
        header=header,
        ops=ops,
        arrays=arrays,
        classes=classes,
        statics=statics,
        spec_toml=toml,
    )
