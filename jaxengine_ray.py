"""Start a local Ray cluster before `import jaxengine`, so that its head and workers come up (and
the workers import jaxengine) while the command imports jaxengine itself.

`jaxengine simulate --ray local` (the console command, `jaxengine_start`) calls `start_local` first;
`jaxengine.cluster.connect` then takes the cluster from `wait_local` instead of starting one. The
workers inherit this process's environment as it is at the start (the CPU device count is set by
then); the jax settings the command makes later (float width, compilation cache) go with each
task. A command that ends before it connects stops the cluster at exit.

!!! example
    ```python
    import jaxengine_ray
    jaxengine_ray.wait_local()   # None: no cluster was started ahead
    ```
"""

import atexit
import threading
import warnings
from typing import Any


# ray.init's options for a cluster of this machine (also those of jaxengine.cluster.connect).
INIT_OPTIONS: dict[str, Any] = dict(
    include_dashboard=False, log_to_driver=False, logging_level="ERROR"
)
_state: dict[str, Any] = {"thread": None, "started": False, "error": None}
_ready = threading.Event()  # set once the start has finished, well or not


def _warm() -> None:
    """A worker's first task: import jaxengine (jax included) before the first batch arrives."""
    import jaxengine.cluster  # noqa: F401


def _start(num_cpus: int | None) -> None:
    try:
        import ray

        if ray.is_initialized():
            return
        ray.init(num_cpus=num_cpus, **INIT_OPTIONS)
        _state["started"] = True
        # All workers but one: the remaining core imports jaxengine for this process.
        warm = ray.remote(num_cpus=1, max_retries=0)(_warm)
        for _ in range(max(1, int(ray.cluster_resources().get("CPU", 1)) - 1)):
            warm.remote()
    except Exception as e:  # no Ray, or it could not start: connect() tries again and says why
        _state["error"] = e
    finally:
        _ready.set()
    # Ray's processes die with the thread that started them (Linux's parent-death signal goes
    # by thread): this one waits for the process to end.
    threading.Event().wait()


def _stop() -> None:
    """At exit: a cluster started here that nobody connected to is stopped."""
    thread = _state["thread"]
    if thread is None:
        return
    _ready.wait()
    if _state["started"]:
        import ray

        ray.shutdown()


def start_local(num_cpus: int | None = None) -> None:
    """Start a local Ray cluster of `num_cpus` workers (default one a core) in the background;
    its workers (all but one, on more than one core) import jaxengine as soon as they are up.
    Returns at once; a second call does nothing.

    !!! example
        ```python
        import jaxengine_ray
        # jaxengine_ray.start_local()  # then import jaxengine; jaxengine.cluster.connect("local")
        ```
    """
    if _state["thread"] is not None:
        return
    # Ray starts its processes by fork and exec, which JAX's fork warning does not tell apart.
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    thread = threading.Thread(target=_start, args=(num_cpus,), name="ray-start", daemon=True)
    _state["thread"] = thread
    atexit.register(_stop)
    thread.start()


def wait_local() -> bool | None:
    """Wait for the cluster `start_local` started: True once it is up (the caller stops it, with
    `ray.shutdown()`), None where none was started ahead or it failed to start.

    !!! example
        ```python
        import jaxengine_ray
        jaxengine_ray.wait_local()   # None: start_local was not called
        ```
    """
    thread = _state["thread"]
    if thread is None:
        return None
    _ready.wait()
    started, _state["started"] = _state["started"], False  # from here, the caller's to stop
    return True if started else None
