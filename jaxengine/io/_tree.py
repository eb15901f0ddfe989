"""Flatten Modules to `{path: array}` and back, so every file format stores new fields unasked."""

import dataclasses
import importlib
from typing import Any

import numpy as np


def class_path(obj: Any) -> str:
    if isinstance(obj, Record):
        return obj._class_name
    cls = type(obj)
    return f"{cls.__module__}:{cls.__qualname__}"


def _is_node(x: Any) -> bool:
    return isinstance(x, Record) or (dataclasses.is_dataclass(x) and not isinstance(x, type))


def _field_names(obj: Any) -> tuple[str, ...]:
    if isinstance(obj, Record):
        return obj.fields()
    return tuple(f.name for f in dataclasses.fields(obj))


def flatten(
    obj: Any, prefix: str = "", keep=None
) -> tuple[dict[str, np.ndarray], dict[str, str], dict[str, Any]]:
    """Walk the dataclass fields of `obj` (an `eqx.Module`, nested Modules included).

    `keep` (a set of top-level field names) leaves the other fields out.

    **Returns:** `(arrays, classes, statics)`: `arrays` maps `"wiebe/start_deg"`-style paths to
    numpy arrays; `classes` maps each node's path (`""` for the root) to `"module:qualname"`;
    `statics` maps
    the paths of plain Python fields (structural ints, strings) to their values.
    """
    arrays: dict[str, np.ndarray] = {}
    classes = {prefix: class_path(obj)}
    statics: dict[str, Any] = {}
    for name in _field_names(obj):
        if keep is not None and name not in keep:
            continue  # before converting: a left-out field costs no copy
        value = getattr(obj, name, None)
        path = f"{prefix}/{name}" if prefix else name
        if value is None:
            continue
        if hasattr(value, "_value") and hasattr(value, "_enumeration"):
            # An eqx.Enumeration item (a result code): stored as its integer value.
            arrays[path] = np.asarray(value._value)
        elif _is_node(value):
            a, c, s = flatten(value, path)
            arrays.update(a)
            classes.update(c)
            statics.update(s)
        elif isinstance(value, (bool, int, float, str)):
            statics[path] = value
        else:
            try:
                a = np.asarray(value)
            except (TypeError, ValueError):
                continue
            if a.dtype != object:  # a callable or solver object is not data: leave it out
                arrays[path] = a
    return arrays, classes, statics


class Record:
    """Stand-in for a class not importable here: fields as attributes, `fields()` lists them."""

    def __init__(self, class_name: str, **fields: Any):
        self._class_name = class_name
        self.__dict__.update(fields)

    def fields(self) -> tuple[str, ...]:
        return tuple(k for k in self.__dict__ if not k.startswith("_"))

    def __repr__(self) -> str:
        return f"Record({self._class_name}: {', '.join(self.fields())})"


def _import_class(name: str):
    module, _, qualname = name.partition(":")
    # Only our own classes are rebuilt: a file must never make us import arbitrary code.
    if not (module == "jaxengine" or module.startswith("jaxengine.")):
        return None
    try:
        obj = importlib.import_module(module)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        return None
    return obj if isinstance(obj, type) and dataclasses.is_dataclass(obj) else None


def _build(class_name: str, values: dict[str, Any]):
    cls = _import_class(class_name)
    if cls is not None:
        names = {f.name for f in dataclasses.fields(cls)}
        if names == set(values) or (
            set(values) <= names and _all_optional(cls, names - set(values))
        ):
            # As jax's unflatten does for eqx.Modules: no __init__, so numpy arrays stay numpy.
            obj = object.__new__(cls)
            for f in dataclasses.fields(cls):
                object.__setattr__(obj, f.name, values.get(f.name))
            return obj
    return Record(class_name, **values)


def _all_optional(cls, missing: set[str]) -> bool:
    for f in dataclasses.fields(cls):
        if f.name in missing and f.default is dataclasses.MISSING:
            return False
    return True


def unflatten(
    arrays: dict[str, Any], classes: dict[str, str], statics: dict[str, Any], prefix: str = ""
):
    """Inverse of `flatten`. Missing classes (or fields left out when writing) give a `Record`."""
    values: dict[str, Any] = {}
    depth = prefix.count("/") + 1 if prefix else 0
    children = {}
    for path in list(arrays) + list(statics):
        if prefix and not path.startswith(prefix + "/"):
            continue
        parts = path.split("/")
        name = parts[depth]
        if len(parts) == depth + 1:
            values[name] = arrays[path] if path in arrays else statics[path]
        else:
            children[name] = f"{prefix}/{name}" if prefix else name
    for name, child in children.items():
        values[name] = unflatten(arrays, classes, statics, child)
    return _build(classes.get(prefix, "?:Record"), values)
