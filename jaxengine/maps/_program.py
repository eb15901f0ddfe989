"""The batch program kept on disk between runs, so that a repeat run of the same shapes skips
tracing and lowering (seconds for the simulator) and goes straight to the compilation cache.

The traced program is serialised with `jax.export` under a key of everything it depends on: the
jax and jaxlib versions, the source of the `jaxengine` package, the float width, the backend and
device count, the arguments' tree structure with their static values, shapes and dtypes, and the
static arguments (cycles, options, sensors). A change to any of them is a new key, never a stale
program. Entries are written to a temporary file and renamed into place, so concurrent runs share
a folder safely.
"""

import functools
import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from ._tree_json import treedef_from_json, treedef_to_json


@functools.cache
def source_digest() -> str:
    """A digest of the `jaxengine` package's Python source (any edit gives new program keys)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _describe(leaf) -> str:
    if isinstance(leaf, jax.Array | np.ndarray):
        return f"{leaf.dtype}{list(leaf.shape)}"
    return repr(leaf)


def program_key(args: tuple, static: Any) -> str:
    """The key of a program taking `args` (arrays and static leaves) with `static` settings."""
    from importlib.metadata import version

    leaves, treedef = jax.tree.flatten(args)
    parts = [
        jax.__version__,
        version("jaxlib"),
        source_digest(),
        str(jax.config.jax_enable_x64),
        jax.default_backend(),
        str(jax.device_count()),
        str(treedef),
        ",".join(_describe(x) for x in leaves),
        repr(static),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def _is_array(x) -> bool:
    return isinstance(x, jax.Array | np.ndarray)


class StoredProgram:
    """`fn(*args)` traced once per key and kept in `folder` as a `jax.export` program.

    `fn` takes pytrees of arrays (and static leaves, part of the key) and returns a pytree of
    arrays; `static` (hashable, with a stable repr) is what else fixes the program. Calling it
    returns what `jax.jit(fn)(*args)` would.

    !!! example
        ```python
        import tempfile, jax.numpy as jnp
        from jaxengine.maps import StoredProgram
        prog = StoredProgram(lambda x: {"y": 2 * x}, static="double", folder=tempfile.mkdtemp())
        prog(jnp.arange(3.0))["y"]    # [0, 2, 4], and the traced program is now on disk
        ```
    """

    def __init__(self, fn: Callable, *, static: Any, folder: str | os.PathLike):
        self.fn, self.static, self.folder = fn, static, Path(folder)
        self._loaded: dict[str, tuple[Callable, Any]] = {}
        self.hits = 0  # programs read from disk (the tests count them)

    def __call__(self, *args):
        key = program_key(args, self.static)
        leaves, treedef = jax.tree.flatten(args)
        arrays = [x for x in leaves if _is_array(x)]
        if key not in self._loaded:
            self._loaded[key] = self._load(key) or self._export(key, leaves, treedef)
        call, out_tree = self._loaded[key]
        return jax.tree.unflatten(out_tree, call(*arrays))

    def _paths(self, key: str) -> tuple[Path, Path]:
        return self.folder / f"{key}.jaxexport", self.folder / f"{key}.tree.json"

    def _load(self, key: str):
        prog, tree = self._paths(key)
        try:
            exported = jax.export.deserialize(bytearray(prog.read_bytes()))
            out_tree = treedef_from_json(tree.read_text())
        except Exception:  # absent, partial or from an incompatible jax: trace afresh
            return None
        if out_tree is None:
            return None
        self.hits += 1
        return jax.jit(exported.call), out_tree

    def _export(self, key: str, leaves: list, treedef):
        is_arr = [_is_array(x) for x in leaves]
        statics = [None if a else x for x, a in zip(leaves, is_arr, strict=True)]
        out_tree = []

        def flat(*arrays):
            it = iter(arrays)
            full = [next(it) if a else s for a, s in zip(is_arr, statics, strict=True)]
            out, tree = jax.tree.flatten(self.fn(*jax.tree.unflatten(treedef, full)))
            out_tree.append(tree)
            return out

        arrays = [x for x in leaves if _is_array(x)]
        shapes = [jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=_sharding(x)) for x in arrays]
        exported = jax.export.export(jax.jit(flat))(*shapes)
        try:
            tree_json = treedef_to_json(out_tree[0])
            if tree_json is not None:  # else: an output tree without a JSON form, not kept
                self.folder.mkdir(parents=True, exist_ok=True)
                blobs = (exported.serialize(), tree_json.encode())
                # the tree last: a reader needs both, so it sees a whole entry or none
                for path, data in zip(self._paths(key), blobs, strict=True):
                    tmp = path.with_suffix(f".{os.getpid()}.tmp")
                    tmp.write_bytes(data)
                    os.replace(tmp, path)  # atomic
        except (OSError, ImportError):
            pass  # a read-only cache (or no flatbuffers): run without keeping the program
        return jax.jit(exported.call), out_tree[0]


def _sharding(x):
    s = getattr(x, "sharding", None)
    return s if s is not None and len(s.device_set) > 1 else None
