"""A pytree's structure as JSON: the stored program's output tree, without pickle.

Nodes are dataclasses and `eqx.Module`s named by their stable names (`je.io.register_class`),
tuples, lists, dicts and None; leaves are marked; static fields keep their JSON values. A tree
with anything else has no JSON form (`None`), and the program is then traced afresh.
"""

import dataclasses
import json

import jax

from jaxengine.io import class_named, stable_name


class _Leaf:
    """The marker put where the tree has a leaf."""


_LEAF = _Leaf()


class _NoJson(Exception):
    pass


def _describe(x):
    if x is _LEAF:
        return {"leaf": True}
    if x is None or isinstance(x, bool | int | float | str):
        return {"value": x}
    if isinstance(x, tuple | list):
        return {"tuple" if isinstance(x, tuple) else "list": [_describe(v) for v in x]}
    if isinstance(x, dict) and all(isinstance(k, str) for k in x):
        return {"dict": {k: _describe(v) for k, v in x.items()}}
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        name = stable_name(type(x))
        if name is None or class_named(name) is not type(x):
            raise _NoJson(type(x))
        fields = {f.name: _describe(getattr(x, f.name)) for f in dataclasses.fields(x)}
        return {"class": name, "fields": fields}
    raise _NoJson(type(x))


def _build(d):
    if "leaf" in d:
        return 0
    if "value" in d:
        return d["value"]
    if "tuple" in d:
        return tuple(_build(v) for v in d["tuple"])
    if "list" in d:
        return [_build(v) for v in d["list"]]
    if "dict" in d:
        return {k: _build(v) for k, v in d["dict"].items()}
    cls = class_named(d["class"])
    if cls is None:
        raise _NoJson(d["class"])
    obj = object.__new__(cls)
    for k, v in d["fields"].items():
        object.__setattr__(obj, k, _build(v))  # frozen dataclasses: set as their own init does
    return obj


def treedef_to_json(treedef) -> str | None:
    """The JSON form of `treedef`, or None when it has none (or does not read back the same)."""
    try:
        text = json.dumps(_describe(jax.tree.unflatten(treedef, [_LEAF] * treedef.num_leaves)))
    except (_NoJson, TypeError, ValueError):
        return None
    return text if treedef_from_json(text) == treedef else None


def treedef_from_json(text: str):
    """The treedef `treedef_to_json` wrote, or None when it cannot be rebuilt here."""
    try:
        return jax.tree.structure(_build(json.loads(text)))
    except (_NoJson, KeyError, TypeError, ValueError):
        return None
