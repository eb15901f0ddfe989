"""Zarr v3 datasets: the HDF5 layout as a folder of chunks, for runs written by a cluster.

Layout (format_version 2, the names of `_hdf5`):

    zarr.json              attributes: format="jaxengine-dataset", format_version,
                           jaxengine_version, created_utc, seed, n_ops, n_cycles, engine,
                           options, meta, classes, statics (JSON values), spec (the TOML text)
    ops/<field>            [op]              OperatingPoint fields
    done                   [op] uint8        1 once that operating point is written
    result/<field>         [op, ...]         SimResult fields, nested Modules as groups
    sensors/<name>/<field> [op, ...]         sensor outputs

Every array is chunked by the batch along `op` (one chunk file per batch and array, whole along
the other axes, uncompressed as the HDF5 files are) and names its dimensions (`op`, `cycle`,
`cylinder`, `sample`, ... from the result's shape annotations), so `xarray.open_zarr(path,
group="result")` gives labelled arrays. The store's metadata is written and consolidated once,
when it is made; a batch write touches only its chunk files (each written to a temporary file and
renamed) and then its `done` flags, so a run killed mid-batch keeps every finished batch.
"""

import dataclasses
import datetime
import functools
import json
import os
import shutil
import typing
import warnings
from typing import Any

import numpy as np

from . import _classes
from ._errors import DatasetError
from ._hdf5 import FORMAT, FORMAT_VERSION, _index, _json, newer_format
from ._version import JAXENGINE_VERSION


EXTENSIONS = (".zarr",)
# The result's annotation names, as dimension names (singular, spelt out).
_DIM_NAMES = {"cycles": "cycle", "cyl": "cylinder", "samples": "sample", "masses": "mass"}


def _zarr():
    try:
        import zarr
    except ImportError:
        raise DatasetError(
            "Zarr stores need the zarr package: pip install 'jaxengine[cluster]'"
        ) from None
    return zarr


def is_zarr_path(path: str) -> bool:
    """Whether `path` names a Zarr store: a `.zarr` name, or a folder holding `zarr.json`."""
    path = os.fspath(path).rstrip("/")
    return path.lower().endswith(EXTENSIONS) or os.path.isfile(os.path.join(path, "zarr.json"))


def is_zarr_dataset(path: str) -> bool:
    """Whether `path` is a Zarr store that jaxengine wrote (its root says format=FORMAT).

    !!! example
        ```python
        je.io.is_zarr_dataset("run.h5")   # False: an HDF5 file
        ```
    """
    try:
        with open(os.path.join(path, "zarr.json")) as fh:
            root = json.load(fh)
    except (OSError, ValueError):
        return False
    return isinstance(root, dict) and root.get("attributes", {}).get("format") == FORMAT


def check_ours(path: str, *, action: str) -> None:
    """DatasetError unless `path` is a jaxengine Zarr store; `action` says what happens instead."""
    if not is_zarr_dataset(path):
        what = "a folder" if os.path.isdir(path) else "a file"
        raise DatasetError(
            f"{path}: {what} but not a jaxengine Zarr store (no zarr.json with "
            f"format='{FORMAT}'); {action}"
        )


def remove(path: str) -> None:
    """Delete the jaxengine Zarr store at `path`; anything else there is refused, not deleted."""
    check_ours(path, action="it is not deleted: remove it yourself if it should go")
    shutil.rmtree(path)


def _annotations(cls) -> dict[str, str]:
    """`{field: "cycles cyl samples"}` of a class's jaxtyping annotations (empty if none)."""
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # an annotation that does not resolve: fall back to generic names
        return {}
    return {k: v.dim_str for k, v in hints.items() if isinstance(getattr(v, "dim_str", None), str)}


def dimension_names(layout: dict[str, tuple], classes: dict[str, str]) -> dict[str, list[str]]:
    """`{path: ["op", ...]}`: each array's dimensions, from its class's shape annotation where it
    names every axis, else those of an annotated array of its group with the same shape, else
    `<group>_dim<k>`; a name whose length differs within a group is made the field's own, so
    that each group opens as one xarray Dataset."""
    named: dict[str, list[str]] = {}
    for path, (shape, _) in layout.items():
        parent, _, field = path.rpartition("/")
        cls = _classes.class_named(classes.get(parent, "").removeprefix("Record:"))
        words = _annotations(cls).get(field, "").split() if dataclasses.is_dataclass(cls) else []
        if len(words) == len(shape) and all(w.isidentifier() for w in words):
            named[path] = [_DIM_NAMES.get(w, w) for w in words]
    dims: dict[str, list[str]] = {}
    for path, (shape, _) in sorted(layout.items()):
        parent = path.rpartition("/")[0]
        alike = [
            named[p]
            for p in sorted(named)
            if p.rpartition("/")[0] == parent and tuple(layout[p][0]) == tuple(shape)
        ]
        group = parent.rpartition("/")[2]
        words = named.get(path) or (alike[0] if alike else None)
        dims[path] = ["op", *(words or [f"{group}_dim{k + 1}" for k in range(len(shape))])]
    sizes: dict[tuple[str, str], set[int]] = {}
    for path, names in dims.items():
        for name, n in zip(names[1:], layout[path][0]):
            sizes.setdefault((path.rpartition("/")[0], name), set()).add(int(n))
    for path, names in dims.items():
        group, _, field = path.rpartition("/")
        dims[path] = ["op"] + [
            name if len(sizes[(group, name)]) == 1 else f"{field}_{name}" for name in names[1:]
        ]
    return dims


def create(
    path: str,
    *,
    n_ops: int,
    ops: dict[str, np.ndarray],
    layout: dict[str, tuple[tuple[int, ...], np.dtype]],
    classes: dict[str, str],
    statics: dict[str, Any],
    spec_toml: str,
    header: dict[str, Any],
    chunk: int,
) -> None:
    """Make an empty store at `path` (replacing a folder there): every array, nothing done.

    `layout` maps `"result/pressure"`-style paths to the per-operating-point shape and dtype;
    `chunk`: operating points per chunk (the batch size).
    """
    zarr = _zarr()
    if os.path.exists(path):
        shutil.rmtree(path)
    chunk = max(1, min(int(chunk), int(n_ops)))
    root = zarr.open_group(path, mode="w", zarr_format=3)
    root.attrs.update(
        {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "jaxengine_version": JAXENGINE_VERSION,
            "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "n_ops": int(n_ops),
            "seed": int(header.get("seed", -1)),
            "n_cycles": int(header.get("n_cycles", -1)),
            "engine": str(header.get("engine", "")),
            **{
                k: json.loads(_json(v))
                for k, v in (
                    ("options", header.get("options", {})),
                    ("meta", header.get("meta", {})),
                    ("classes", classes),
                    ("statics", statics),
                )
            },
            "spec": spec_toml,
        }
    )
    for name, value in ops.items():
        a = np.asarray(value).reshape(n_ops)
        z = root.create_array(
            f"ops/{name}", shape=a.shape, dtype=a.dtype, chunks=a.shape, dimension_names=["op"]
        )
        z[...] = a
    root.create_array(
        "done", shape=(n_ops,), dtype="uint8", chunks=(chunk,), fill_value=0, dimension_names=["op"]
    )
    dims = dimension_names(layout, classes)
    for p, (shape, dtype) in layout.items():
        root.create_array(
            p,
            shape=(n_ops, *shape),
            dtype=dtype,
            chunks=(chunk, *shape),
            compressors=None,
            fill_value=0,
            dimension_names=dims[p],
        )
    with warnings.catch_warnings():  # zarr: consolidated metadata is not yet in the v3 spec
        warnings.simplefilter("ignore")
        zarr.consolidate_metadata(path)


@functools.lru_cache(maxsize=4)
def _opened(path: str, stamp: int):
    """The store's writable group and arrays, opened once per store (`stamp`: its root's
    mtime, so a store made again at the same path is opened again)."""
    root = _zarr().open_group(path, mode="r+", use_consolidated=False)
    return {p: root[p] for p in ["done", *array_paths(root)]}


def write_batch(path: str, indices, arrays: dict[str, np.ndarray]) -> None:
    """Write operating points `indices` (increasing) of every array, then mark them done."""
    indices = np.asarray(indices)
    opened = _opened(path, os.stat(os.path.join(path, "zarr.json")).st_mtime_ns)
    sel = _index(indices)
    for p, value in arrays.items():
        if p not in opened:
            raise DatasetError(f"{path}: has no array '{p}' to write; it was made by another run")
        if isinstance(sel, slice):
            opened[p][sel] = value
        else:
            opened[p].oindex[sel] = value
    # The flags go last: a batch killed before this line reads as not done and is redone.
    if isinstance(sel, slice):
        opened["done"][sel] = 1
    else:
        opened["done"].oindex[sel] = 1


def open_store(path: str):
    """The store's root group, every failure a one-line `DatasetError`."""
    zarr = _zarr()
    if not os.path.isdir(path):
        raise DatasetError(f"{path}: no such Zarr store")
    check_ours(path, action="give a store that jaxengine simulate or je.io.save wrote")
    try:
        root = zarr.open_group(path, mode="r", use_consolidated=False)
    except Exception as e:
        raise DatasetError(f"{path}: damaged Zarr store ({e}); regenerate it") from None
    version = int(root.attrs.get("format_version", 0))
    if version > FORMAT_VERSION:
        raise DatasetError(newer_format(path, version, str(root.attrs.get("jaxengine_version"))))
    return root


def read_header(root) -> dict[str, Any]:
    """The store's metadata as a dict, the keys of `_hdf5.read_header`."""
    a = dict(root.attrs)
    done = np.asarray(root["done"][...]).astype(bool)
    return {
        "format": "zarr",
        "format_version": int(a["format_version"]),
        "jaxengine_version": str(a["jaxengine_version"]),
        "created_utc": str(a["created_utc"]),
        "n_ops_total": int(a["n_ops"]),
        "seed": int(a["seed"]),
        "n_cycles": int(a["n_cycles"]),
        "engine": str(a["engine"]),
        "options": a["options"],
        **dict(a["meta"]),
        "classes": a["classes"],
        "statics": a["statics"],
        "spec_toml": str(a["spec"]),
        "done": done,
        "complete": bool(done.all()),
    }


def header_and_ops(path: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """`(header, ops_arrays)` of the store at `path` (what a resumed writer compares)."""
    root = open_store(path)
    ops = {k: np.asarray(v[...]) for k, v in root["ops"].arrays()}
    return read_header(root), ops


def array_paths(root) -> list[str]:
    """Paths of the stored result and sensor arrays (`result/...`, `sensors/...`)."""
    out = []
    for top in ("result", "sensors"):
        if top in root:
            out += [f"{top}/{name}" for name, _ in root[top].arrays()]
            out += [f"{top}/{p}" for p in _nested(root[top])]
    return sorted(out)


def _nested(group, prefix: str = "") -> list[str]:
    out = []
    for name, sub in group.groups():
        out += [f"{prefix}{name}/{a}" for a, _ in sub.arrays()]
        out += _nested(sub, f"{prefix}{name}/")
    return out


def read(path: str, *, ops=None):
    """Read `(header, ops_arrays, arrays)` of the done operating points (or of those in `ops`)."""
    root = open_store(path)
    try:
        h = read_header(root)
        present = np.flatnonzero(h["done"])
        if ops is not None:
            try:
                want = np.atleast_1d(np.arange(h["n_ops_total"])[ops])
            except IndexError:
                raise DatasetError(
                    f"{path}: has no operating point {ops!r}; it holds 0..{h['n_ops_total'] - 1}"
                ) from None
            missing = np.setdiff1d(want, present)
            if missing.size:
                raise DatasetError(
                    f"{path}: operating point {int(missing[0])} is not in the store "
                    f"({present.size} of {h['n_ops_total']} written); pick one that is done, "
                    "or finish the run with --resume"
                )
            present = np.unique(want)
        sel = _index(present)

        def get(z):
            if not present.size:
                return np.empty((0, *z.shape[1:]), z.dtype)
            return np.asarray(z[sel] if isinstance(sel, slice) else z.oindex[sel])

        op_arrays = {k: get(v) for k, v in root["ops"].arrays()}
        arrays = {p: get(root[p]) for p in array_paths(root)}
    except (OSError, KeyError, ValueError) as e:
        if isinstance(e, DatasetError):
            raise
        raise DatasetError(f"{path}: damaged Zarr store ({e}); regenerate it") from None
    h["op_index"] = present
    return h, op_arrays, arrays
