"""ASAM MDF4 export (asammdf): what INCA, CANape and indicating systems exchange.

One file, three kinds of channel group per operating point `i` (acquisition names say which):

- `op{i} crank angle`: the crank-angle signals (`pressure`, `temperature`, `mfb`, `omega`, ...) of
  every cycle, one after the other, one channel per cylinder (`pressure_cyl2`); the master is time
  (s, `cycle_start_s + time`, cylinder 1's axis: cylinder c's samples are at its own crank angle,
  `crank_angle_deg`, which is `cylinder_phase_deg[c]` later on that axis).
- `op{i} cycle`: per-cycle labels (`imep_pa_cyl1`, `mfb50_deg_cyl1`, `bmep_pa`, `wiebe.m_cyl1`),
  master the cycle start time (s).
- `op{i} samples N`: everything else (sensor edge times, `volume`), flattened, master the index.

A group `operating points` holds the OperatingPoint fields over the index. Each channel's comment
is JSON naming the array and the position it came from, and the attachment `jaxengine.json` holds
the header (spec TOML, seed, version, options, shapes), so `je.io.load` rebuilds the arrays exactly.
"""

import json
import os

import numpy as np

from . import _portable
from ._errors import DatasetError


_UNITS = {
    "pressure": "Pa",
    "temperature": "K",
    "omega": "rad/s",
    "volume": "m^3",
    "time": "s",
    "trapped_mass": "kg",
    "energy_j": "J",
}
_SUFFIX_UNITS = {
    "_pa": "Pa",
    "_deg": "deg",
    "_s": "s",
    "_k": "K",
    "_bar": "bar",
    "_rpm": "1/min",
    "_mg": "mg",
    "_j": "J",
    "_hz": "Hz",
}


def _unit(name: str) -> str:
    if name in _UNITS:
        return _UNITS[name]
    for suffix, unit in _SUFFIX_UNITS.items():
        if name.endswith(suffix):
            return unit
    return ""


def _channel_name(path: str, index: tuple[int, ...], cylinder_axis: bool) -> str:
    base = ".".join(path.split("/")[1:])  # result/wiebe/m -> wiebe.m; sensors/wheel/x -> wheel.x
    if not index:
        return base
    if cylinder_axis and len(index) == 1:
        return f"{base}_cyl{index[0] + 1}"
    return base + "_" + "_".join(str(k) for k in index)


def write(path: str, *, header, ops, arrays, classes, statics, spec_toml: str) -> None:
    from asammdf import MDF, Signal

    n_ops = len(ops["speed_rpm"])
    text = _portable.pack(
        header, n_ops=n_ops, arrays=arrays, classes=classes, statics=statics, spec_toml=spec_toml
    )
    get = lambda p: arrays.get(f"result/{p}")
    n_samples = get("crank_angle_deg").shape[-1] if get("crank_angle_deg") is not None else None
    n_cycles = get("cycle_start_s").shape[-1] if get("cycle_start_s") is not None else None
    n_cyl = get("cylinder_phase_deg").shape[-1] if get("cylinder_phase_deg") is not None else None
    mdf = MDF(version="4.10")
    idx = np.arange(n_ops, dtype=np.float64)
    mdf.append(
        [
            Signal(np.asarray(v), idx, name=k, unit=_unit(k), comment=json.dumps({"op_field": k}))
            for k, v in ops.items()
        ],
        acq_name="operating points",
    )
    for i in range(n_ops):
        groups: dict[tuple, list] = {}
        for p, a in arrays.items():
            a = a[i]
            sh = a.shape
            if n_cycles and n_samples and a.ndim >= 2 and sh[0] == n_cycles and sh[-1] == n_samples:
                kind, split = "angle", a.ndim - 2
                per = lambda m: a[(slice(None), *m, slice(None))].reshape(-1)
            elif n_cycles and a.ndim >= 1 and sh[0] == n_cycles:
                kind, split = "cycle", a.ndim - 1
                per = lambda m: a[(slice(None), *m)]
            else:
                kind, split = "samples", 0
                per = lambda m: a.reshape(-1)
            inner = sh[1 : 1 + split] if kind != "samples" else ()
            cyl = n_cyl is not None and len(inner) == 1 and inner[0] == n_cyl
            for m in np.ndindex(*inner):
                samples = np.ascontiguousarray(per(m))
                key = (kind, samples.size)
                comment = json.dumps({"path": p, "op": i, "index": list(m), "kind": kind})
                groups.setdefault(key, []).append(
                    dict(
                        samples=samples,
                        name=_channel_name(p, m, cyl),
                        unit=_unit(p.split("/")[-1]),
                        comment=comment,
                    )
                )
        for (kind, size), signals in groups.items():
            master = np.arange(size, dtype=np.float64)
            if kind == "angle" and get("time") is not None and get("cycle_start_s") is not None:
                t = get("cycle_start_s")[i][:, None].astype(np.float64) + get("time")[i].astype(
                    np.float64
                )
                master = t.reshape(-1)
            elif kind == "cycle" and get("cycle_start_s") is not None:
                master = get("cycle_start_s")[i].astype(np.float64)
            if not np.all(np.isfinite(master)):
                master = np.arange(
                    size, dtype=np.float64
                )  # a failed simulation (NaN time): index it
            name = {"angle": f"op{i} crank angle", "cycle": f"op{i} cycle"}.get(
                kind, f"op{i} samples {size}"
            )
            mdf.append([Signal(timestamps=master, **kw) for kw in signals], acq_name=name)
    mdf.attach(
        text.encode(),
        file_name="jaxengine.json",
        comment="jaxengine dataset header",
        mime="application/json",
        embedded=True,
    )
    root, ext = os.path.splitext(path)
    # asammdf picks the suffix itself, so use the path it reports; the rename makes the file whole.
    tmp = mdf.save(f"{root}.part{ext or '.mf4'}", overwrite=True)
    mdf.close()
    os.replace(tmp, path)


def read(path: str):
    from asammdf import MDF

    try:
        mdf = MDF(path)
    except Exception as e:
        # asammdf's half-built reader then fails again in __del__; collect it quietly here.
        import gc
        import sys

        hook, sys.unraisablehook = sys.unraisablehook, lambda *_: None
        try:
            e.__traceback__ = None
            gc.collect()
        finally:
            sys.unraisablehook = hook
        raise DatasetError(f"{path}: not a readable MDF4 file, it may be truncated ({e})") from None
    try:
        text = None
        for k, at in enumerate(mdf.attachments):
            if str(getattr(at, "file_name", "")).endswith("jaxengine.json"):
                text = mdf.extract_attachment(k)[0]
        if text is None:
            raise DatasetError(
                f"{path}: an MDF file but not a jaxengine dataset (no jaxengine.json attachment)"
            )
        h = _portable.unpack(path, bytes(text).decode(), "MDF4")
        n = h["n_ops_total"]
        layout = h.pop("layout")
        arrays = {p: np.empty((n, *shape), np.dtype(dt)) for p, (shape, dt) in layout.items()}
        ops = {}
        for g, group in enumerate(mdf.groups):
            for c in range(len(group.channels)):
                if c == 0 and group.channels[0].name in ("time", "t"):
                    continue
                s = mdf.get(group=g, index=c, raw=False)
                try:
                    where = json.loads(s.comment)
                except (TypeError, ValueError):
                    continue  # a channel someone else added: not ours to place
                if "op_field" in where:
                    ops[where["op_field"]] = np.asarray(s.samples, float)
                    continue
                a = arrays[where["path"]]
                i, m = where["op"], tuple(where["index"])
                target = a[i]
                if where["kind"] == "angle":
                    shape = (target.shape[0], target.shape[-1])
                    target[(slice(None), *m, slice(None))] = s.samples.reshape(shape)
                elif where["kind"] == "cycle":
                    target[(slice(None), *m)] = s.samples
                else:
                    a[i] = s.samples.reshape(target.shape)
    except DatasetError:
        raise
    except Exception as e:
        raise DatasetError(
            f"{path}: damaged jaxengine MDF4 file ({type(e).__name__}: {e})"
        ) from None
    finally:
        mdf.close()
    return h, ops, arrays
