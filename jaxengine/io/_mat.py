"""MATLAB .mat export (scipy.io, MAT v5): structs `ops`, `result`, `sensors`, plus the header.

In MATLAB: `d = load('run.mat'); squeeze(d.result.pressure(1, :, 1, :))` is operating point 1's
cylinder-1 pressure, cycles by crank angle (Pa); `d.result.crank_angle_deg(1, :)` is the axis.
`d.spec_toml` is the engine spec, `d.jaxengine` the JSON header (seed, version, options, layout).
"""

from typing import Any

import numpy as np

from . import _portable
from ._errors import DatasetError


def _nest(arrays: dict[str, np.ndarray], top: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for p, a in arrays.items():
        parts = p.split("/")
        if parts[0] != top:
            continue
        d = out
        for k in parts[1:-1]:
            d = d.setdefault(k, {})
        d[parts[-1]] = a
    return out


def write(path: str, *, header, ops, arrays, classes, statics, spec_toml: str) -> None:
    try:
        import scipy.io
    except ImportError:
        raise DatasetError("MATLAB export needs scipy: pip install scipy") from None
    n_ops = len(ops["speed_rpm"])
    text = _portable.pack(
        header, n_ops=n_ops, arrays=arrays, classes=classes, statics=statics, spec_toml=spec_toml
    )
    data = {
        "jaxengine": text,
        "spec_toml": spec_toml,
        "ops": {k: np.asarray(v).reshape(n_ops, 1) for k, v in ops.items()},
        "result": _nest(arrays, "result"),
    }
    sensors = _nest(arrays, "sensors")
    if sensors:
        data["sensors"] = sensors
    try:
        scipy.io.savemat(path, data, long_field_names=True, oned_as="column")
    except ValueError as e:
        raise DatasetError(
            f"{path}: cannot write MAT v5 ({e}); MAT v5 holds at most 2 GiB per "
            "array, write HDF5 (.h5, which MATLAB reads with h5read) instead"
        ) from None


def read(path: str):
    import scipy.io

    try:
        m = scipy.io.loadmat(path, simplify_cells=True)
    except Exception as e:
        raise DatasetError(
            f"{path}: not a readable MATLAB file, it may be truncated ({e})"
        ) from None
    if "jaxengine" not in m:
        raise DatasetError(
            f"{path}: a MATLAB file but not a jaxengine dataset (no 'jaxengine' header)"
        )
    h = _portable.unpack(path, str(m["jaxengine"]), "MATLAB")
    n = h["n_ops_total"]
    layout = h.pop("layout")
    ops = {k: np.asarray(v, float).reshape(n) for k, v in m["ops"].items()}
    arrays = {}
    for p, (shape, dtype) in layout.items():
        d = m
        for k in p.split("/"):
            d = d[k]
        arrays[p] = np.asarray(d).astype(np.dtype(dtype)).reshape(n, *shape)
    return h, ops, arrays
