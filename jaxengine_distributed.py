"""Join several processes with `jax.distributed` before `import jaxengine` starts jax.

jax joins processes only before its backend starts, and importing `jaxengine` starts it (the
engine spec's defaults are jax arrays), so this module imports jax alone: call `initialize` first,
then import jaxengine, then `jaxengine.cluster.data_mesh()` spans the devices of every process.

!!! example
    ```python
    import jaxengine_distributed
    # in each of two processes, with its own process_id (process 0 hosts the coordinator):
    # jaxengine_distributed.initialize("10.0.0.1:1234", num_processes=2, process_id=0)
    ```
"""

import socket
import time


COORDINATOR_TIMEOUT_S = 60.0


class CoordinatorError(RuntimeError):
    """`jax.distributed` could not start; the message names the coordinator and the fix."""


def _wait_for(host: str, port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection((host, port), timeout=1.0).close()
            return
        except OSError as e:
            if time.monotonic() > deadline:
                raise CoordinatorError(
                    f"coordinator {host}:{port}: nothing answered for {timeout_s:g} s "
                    f"({e.strerror or e}); start process 0 first (it hosts the coordinator), "
                    "give every process the same coordinator address, or raise timeout_s"
                ) from None
            time.sleep(0.2)


def initialize(
    coordinator: str,
    num_processes: int,
    process_id: int,
    *,
    timeout_s: float = COORDINATOR_TIMEOUT_S,
) -> None:
    """Join `num_processes` processes (process 0 hosts the coordinator at `coordinator`,
    "host:port"); afterwards `jax.devices()` lists the devices of all of them.

    A process other than 0 waits at most `timeout_s` (s) for the coordinator, then raises
    `CoordinatorError` naming it, instead of waiting in jax for minutes; so does a call after
    jax has started (after `import jaxengine`).
    """
    import jax
    from jax._src import xla_bridge

    host, _, port = str(coordinator).rpartition(":")
    if not host or not port.isdigit():
        raise CoordinatorError(f"coordinator {coordinator!r}: give host:port, e.g. 127.0.0.1:1234")
    if not 0 <= int(process_id) < int(num_processes):
        raise CoordinatorError(
            f"process_id {process_id}: must be in 0..{int(num_processes) - 1} (num_processes "
            f"{num_processes})"
        )
    if xla_bridge.backends_are_initialized():
        raise CoordinatorError(
            "jax has already started in this process (importing jaxengine starts it): call "
            "jaxengine_distributed.initialize before `import jaxengine`"
        )
    if int(process_id) != 0:
        _wait_for(host.strip("[]"), int(port), timeout_s)
    jax.distributed.initialize(
        coordinator_address=coordinator,
        num_processes=int(num_processes),
        process_id=int(process_id),
        initialization_timeout=max(1, int(timeout_s)),
    )
