"""One BLAS thread for numpy's and scipy's OpenBLAS while a recording is imported.

An import runs many small linear-algebra calls (a 58 x 58 `eigh` for the wheel's tooth errors,
least-squares fits of a few hundred samples, the QR of the TDC search, which jax's CPU LAPACK
takes from scipy's OpenBLAS) between XLA programs. XLA's CPU threads spin for a while after a
program ends; an OpenBLAS call that then wakes its own worker threads waits for a free core: on
2 cores a 0.5 ms `eigh` takes 30 to 100 ms. Matrices this small gain nothing from threads, so the
import runs them on one (the results do not change: each call's arithmetic is the same).
"""

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def blas_threads(n: int = 1) -> Iterator[int]:
    """Run the block with `n` threads in every BLAS library loaded (numpy's and scipy's
    OpenBLAS, found by `threadpoolctl`); the previous counts come back after it. Yields how many
    libraries it set (0 where none is found: then nothing changes).

    !!! example
        ```python
        import numpy as np
        from jaxengine.recording import blas_threads
        with blas_threads(1):
            w = np.linalg.eigvalsh(np.eye(3))
        w.tolist()              # [1.0, 1.0, 1.0]
        ```
    """
    # threadpoolctl (joblib's) finds every BLAS the process has loaded and restores its count
    from threadpoolctl import threadpool_info, threadpool_limits

    with threadpool_limits(limits=int(n), user_api="blas"):
        yield sum(1 for lib in threadpool_info() if lib["user_api"] == "blas")
