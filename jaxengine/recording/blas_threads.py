"""One BLAS thread for numpy's and scipy's OpenBLAS while a recording is imported.

An import runs many small linear-algebra calls (a 58 x 58 `eigh` for the wheel's tooth errors,
least-squares fits of a few hundred samples, the QR of the TDC search, which jax's CPU LAPACK
takes from scipy's OpenBLAS) between XLA programs. XLA's CPU threads spin for a while after a
program ends; an OpenBLAS call that then wakes its own worker threads waits for a free core: on
2 cores a 0.5 ms `eigh` takes 30 to 100 ms. Matrices this small gain nothing from threads, so the
import runs them on one (the results do not change: each call's arithmetic is the same).
"""

import contextlib
import ctypes
import os
from collections.abc import Iterator


# (set, get) symbol pairs of OpenBLAS builds: numpy's and scipy's wheels rename them.
_SYMBOLS = tuple(
    (f"{prefix}_set_num_threads{suffix}", f"{prefix}_get_num_threads{suffix}")
    for prefix in ("scipy_openblas", "openblas")
    for suffix in ("64_", "")
)
_LIBS: dict[str, tuple | None] = {}


def _loaded_openblas() -> list[str]:
    """Paths of the OpenBLAS libraries this process has loaded (Linux; elsewhere none)."""
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower()}
    except OSError:
        return []
    return sorted(p for p in paths if os.path.isfile(p))


def _controls(path: str):
    """(set, get) functions of the library at `path`, or None when it has neither."""
    if path not in _LIBS:
        _LIBS[path] = None
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            return None
        for set_name, get_name in _SYMBOLS:
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                setter, getter = getattr(lib, set_name), getattr(lib, get_name)
                setter.argtypes, setter.restype = [ctypes.c_int], None
                getter.argtypes, getter.restype = [], ctypes.c_int
                _LIBS[path] = (setter, getter)
                break
    return _LIBS[path]


@contextlib.contextmanager
def blas_threads(n: int = 1) -> Iterator[int]:
    """Run the block with `n` threads in every OpenBLAS library loaded (numpy's, scipy's);
    the previous counts come back after it. Yields how many libraries it set (0 where none is
    found, e.g. another BLAS: then nothing changes).

    !!! example
        ```python
        import numpy as np
        from jaxengine.recording import blas_threads
        with blas_threads(1):
            w = np.linalg.eigvalsh(np.eye(3))
        w.tolist()              # [1.0, 1.0, 1.0]
        ```
    """
    saved = []
    for path in _loaded_openblas():
        ctl = _controls(path)
        if ctl is None:
            continue
        setter, getter = ctl
        saved.append((setter, int(getter())))
        setter(int(n))
    try:
        yield len(saved)
    finally:
        for setter, before in saved:
            setter(before)
