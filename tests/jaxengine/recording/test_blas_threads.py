"""One OpenBLAS thread inside `blas_threads`, the previous counts after it."""

import ctypes
import glob
import os

import numpy as np
import pytest

from jaxengine.recording import blas_threads


def _numpy_openblas_threads() -> int | None:
    libs = glob.glob(
        os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "*openblas*")
    )
    for path in libs:
        lib = ctypes.CDLL(path)
        for name in ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads"):
            if hasattr(lib, name):
                return int(getattr(lib, name)())
    return None


def test_one_thread_inside_and_the_count_restored_after():
    before = _numpy_openblas_threads()
    if before is None:
        pytest.skip("numpy is not linked to a bundled OpenBLAS")
    with blas_threads(1) as n:
        assert n >= 1
        assert _numpy_openblas_threads() == 1
        w = np.linalg.eigvalsh(np.diag([3.0, 1.0, 2.0]))
    np.testing.assert_allclose(w, [1.0, 2.0, 3.0])
    assert _numpy_openblas_threads() == before


def test_a_decorated_function_keeps_its_name_and_runs_on_one_thread():
    @blas_threads(1)
    def inside():
        """Doc."""
        return _numpy_openblas_threads()

    if _numpy_openblas_threads() is None:
        pytest.skip("numpy is not linked to a bundled OpenBLAS")
    assert inside() == 1
    assert inside.__name__ == "inside" and inside.__doc__ == "Doc."
