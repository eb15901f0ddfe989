"""MFB50 sensor files (.eqx): a JSON header line, then `eqx.tree_serialise_leaves` bytes. No pickle.

The header holds everything needed to rebuild the model's skeleton (shapes, input names, the
sensor set-up), the crank spec as TOML (`je.spec_to_toml`), so a file is self-contained, and the
engine and sensor layout of the training data (`trained_for`, `je.io.layout`), which
`check_trained_for` compares with the data a prediction is asked for.
"""

from __future__ import annotations

import json
import os

import equinox as eqx
import jax.numpy as jnp

import jaxengine as je
from estimators.mfb50.lolimot import Lolimot
from estimators.mfb50.sensor import MFB50Sensor


FORMAT = "jaxengine-mfb50-lolimot"
VERSION = 2  # 2: split_inputs and training statistics (out-of-region test); reads 1
SPEED_GRID_DEG = 1.0  # the crank-angle grid the sensor's speed input is resampled to (deg)
REQUIRED = (
    "n_models",
    "n_inputs",
    "dtype",
    "input_names",
    "sensor",
    "variant",
    "cutoff_order",
    "cylinders",
    "average_cycles",
    "spec_toml",
)

je.io.register_class(Lolimot, "Lolimot")
je.io.register_class(MFB50Sensor, "MFB50Sensor")


def save_mfb50(
    path: str | os.PathLike, sensor: MFB50Sensor, *, meta: dict | None = None, trained_for=None
) -> None:
    """Write an `MFB50Sensor` to `path` (JSON header + serialised leaves).

    `trained_for`: the training `je.io.Dataset` or its `je.io.layout` (default: the engine of
    `sensor.spec`), so that `predict` can refuse data of another engine or wheel.

    !!! example
        ```python
        import numpy as np, jaxengine as je, estimators, fit
        x = np.random.default_rng(0).uniform(-1, 1, (200, 15))  # 15 inputs a cycle
        model, _ = fit.lolimot(x, 10.0 + x[:, 6], n_models=2)    # (see lolimot_inputs)
        sensor = estimators.MFB50Sensor(model, je.presets.get("dmb-i4"))
        estimators.save_mfb50("mfb50.eqx", sensor); sensor2 = estimators.load_mfb50("mfb50.eqx")
        ```
    """
    m = sensor.model
    spec_layout = je.io.layout(sensor.spec)
    data_layout = (
        je.io.layout(trained_for)
        if isinstance(trained_for, je.io.Dataset)
        else (dict(trained_for or {}))
    )
    header = {
        "format": FORMAT,
        "format_version": VERSION,
        "jaxengine_version": je.io.JAXENGINE_VERSION,
        "architecture": je.io.stable_name(MFB50Sensor),
        "n_models": m.n_models,
        "n_inputs": m.n_inputs,
        "dtype": str(m.centres.dtype),
        "input_names": list(m.input_names),
        "split_inputs": None if m.split_inputs is None else list(m.split_inputs),
        "training_statistics": m.train_whiten is not None,
        "sensor": sensor.sensor,
        "variant": sensor.variant,
        "cutoff_order": sensor.cutoff_order,
        "cylinders": list(sensor.cylinders),
        "average_cycles": sensor.average_cycles,
        "torque_per_bar": sensor.torque_per_bar,
        "misfire_min_threshold": sensor.misfire_min_threshold,
        "speed_only": sensor.speed_only,
        "spec_toml": je.spec_to_toml(sensor.spec),
        "trained_for": {
            **spec_layout,
            **data_layout,
            "sensor": sensor.sensor,
            "speed_grid_deg": SPEED_GRID_DEG,
            "domain": "crank",
        },
        "meta": meta or {},
    }
    with open(path, "wb") as f:
        f.write(json.dumps(header).encode() + b"\n")
        eqx.tree_serialise_leaves(f, m)


def _written_by(header: dict) -> str:
    v = header.get("jaxengine_version", "")
    return f"written by jaxengine {v}" if v else "written by jaxengine 0.1 or a foreign tool"


def read_header(path: str | os.PathLike) -> dict:
    """The JSON header of an MFB50 sensor file (ValueError naming the file if it is not one, is of a
    newer format, holds an unknown class or lacks a field)."""
    try:
        with open(path, "rb") as f:
            line = f.readline(10_000_000)
        header = json.loads(line)
    except (OSError, ValueError, UnicodeDecodeError) as err:
        raise ValueError(
            f"{path}: not a readable MFB50 model file ({err}); write one with "
            "`jaxengine train lolimot`"
        ) from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(
            f"{path}: not an MFB50 LOLIMOT model file (format "
            f"{header.get('format') if isinstance(header, dict) else None!r})"
        )
    if header.get("format_version", 0) > VERSION:
        raise ValueError(
            f"{path}: format_version {header['format_version']} "
            f"({_written_by(header)}) is newer than this jaxengine "
            f"{je.io.JAXENGINE_VERSION} reads ({VERSION}); upgrade jaxengine"
        )
    arch = header.get("architecture", "MFB50Sensor")  # jaxengine 0.1 wrote none
    if not isinstance(arch, str) or je.io.class_named(arch) is not MFB50Sensor:
        raise ValueError(
            f"{path}: holds a {arch!r} model, not an MFB50Sensor this jaxengine "
            f"{je.io.JAXENGINE_VERSION} reads ({_written_by(header)}); read it with "
            "the jaxengine that wrote it, or the `predict` verb of its kind"
        )
    for field in REQUIRED:
        if field not in header:
            raise ValueError(
                f"{path}: MFB50Sensor model file lacks its header field {field!r} "
                f"({_written_by(header)}); train it again with "
                "`jaxengine train lolimot`"
            )
    return header


def load_mfb50(path: str | os.PathLike) -> MFB50Sensor:
    """Read an `MFB50Sensor` written by `save_mfb50`."""
    h = read_header(path)
    m, p = int(h["n_models"]), int(h["n_inputs"])
    dt = jnp.dtype(h["dtype"])
    split = h.get("split_inputs")
    stats = bool(h.get("training_statistics", False))
    skeleton = Lolimot(
        jnp.zeros(p, dt),
        jnp.ones(p, dt),
        jnp.zeros((m, p), dt),
        jnp.ones((m, p), dt),
        jnp.zeros((m, p + 1), dt),
        input_names=tuple(h["input_names"]),
        split_inputs=None if split is None else tuple(int(j) for j in split),
        train_mean=jnp.zeros(p, dt) if stats else None,
        train_whiten=jnp.zeros((p, p), dt) if stats else None,
        train_d2_max=jnp.zeros((), dt) if stats else None,
    )
    with open(path, "rb") as f:
        f.readline(10_000_000)
        try:
            model = eqx.tree_deserialise_leaves(f, skeleton)
        except Exception as err:  # truncated or mismatched leaves
            raise ValueError(
                f"{path}: model data is damaged or does not match its header ({err})"
            ) from None
    return MFB50Sensor(
        model=model,
        spec=je.spec_from_toml(h["spec_toml"]),
        sensor=h["sensor"],
        variant=h["variant"],
        cutoff_order=float(h["cutoff_order"]),
        cylinders=tuple(int(c) for c in h["cylinders"]),
        average_cycles=int(h["average_cycles"]),
        torque_per_bar=bool(h.get("torque_per_bar", False)),
        misfire_min_threshold=float(h.get("misfire_min_threshold", 0.0)),
        speed_only=bool(h.get("speed_only", False)),
    )


def check_trained_for(path: str | os.PathLike, dataset, *, name: str | None = None) -> None:
    """ValueError, one line naming the model file, the field, what the sensor was trained for and
    what `dataset` has, when `dataset` (a `je.io.Dataset` or a dataset file) is not of the engine
    (and, for the wheel sensor, the wheel) the MFB50 sensor at `path` was trained on.

    `name`: what the message calls the data (default its file, or "the data"). A model file without
    that layout (jaxengine 0.1) passes, with a warning that it cannot be checked.
    """
    h = read_header(path)
    trained = h.get("trained_for") or {}
    if isinstance(dataset, je.io.Dataset):
        found, shown = je.io.layout(dataset), "the data"
    else:
        found, shown = je.io.read_layout(dataset), os.fspath(dataset)
    fields = tuple(f for f in je.io.LAYOUT_FIELDS if f != "wheel" or h["sensor"] == "wheel")
    je.io.check_layout(trained, found, model=os.fspath(path), data=name or shown, fields=fields)
