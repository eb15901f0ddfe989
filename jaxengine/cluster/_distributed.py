"""Data parallelism over every device: one `jax.sharding` mesh over the local devices, or over
the devices of several processes joined by `jax.distributed`.

A fit or a training whose loss is a mean over records splits the records along the mesh's one
axis; `jax.jit` then computes each device's share and sums the gradients across devices (and
processes) itself, so the same code runs on one CPU, on the cores of a machine and on a cluster.
"""

import socket
import time
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ._ray import ClusterError


AXIS = "data"
COORDINATOR_TIMEOUT_S = 60.0


def _wait_for(host: str, port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection((host, port), timeout=1.0).close()
            return
        except OSError as e:
            if time.monotonic() > deadline:
                raise ClusterError(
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
    """Join `num_processes` processes with `jax.distributed` (process 0 hosts the coordinator
    at `coordinator`, "host:port"); afterwards `jax.devices()` lists the devices of all of them.

    A process other than 0 waits at most `timeout_s` (s) for the coordinator, then raises
    `ClusterError` naming it, instead of waiting in jax for minutes.

    !!! example
        ```python
        from jaxengine.cluster import initialize
        # on each of two machines (or processes), with its own process_id:
        # initialize("10.0.0.1:1234", num_processes=2, process_id=0)
        ```
    """
    host, _, port = coordinator.rpartition(":")
    if not host or not port.isdigit():
        raise ClusterError(f"coordinator {coordinator!r}: give host:port, e.g. 127.0.0.1:1234")
    if not 0 <= int(process_id) < int(num_processes):
        raise ClusterError(
            f"process_id {process_id}: must be in 0..{int(num_processes) - 1} (num_processes "
            f"{num_processes})"
        )
    if int(process_id) != 0:
        _wait_for(host, int(port), timeout_s)
    jax.distributed.initialize(
        coordinator_address=coordinator,
        num_processes=int(num_processes),
        process_id=int(process_id),
        initialization_timeout=max(1, int(timeout_s)),
    )


def data_mesh(devices=None) -> Mesh:
    """A one-axis mesh (`"data"`) over `devices` (default every device of every process).

    !!! example
        ```python
        from jaxengine.cluster import data_mesh
        data_mesh().shape   # {'data': jax.device_count()}
        ```
    """
    return Mesh(np.asarray(jax.devices() if devices is None else devices), (AXIS,))


def shard_records(mesh: Mesh, local: Any) -> Any:
    """Global arrays split along their leading (record) axis over `mesh`, from this process's
    share `local` (a pytree of arrays, the same leading length in every process and a multiple
    of the process's device count). Single-process: `local` is the whole batch.

    !!! example
        ```python
        from jaxengine.cluster import data_mesh, shard_records
        mesh = data_mesh()
        x = shard_records(mesh, np.ones((jax.device_count() * 2, 3)))
        float(jax.jit(lambda x: x.mean())(x))   # 1.0, each device summing its rows
        ```
    """
    n_local = len(mesh.local_devices)

    def put(a):
        a = np.asarray(a)
        if a.shape[0] % n_local:
            raise ClusterError(
                f"a batch of {a.shape[0]} records does not split over {n_local} local devices; "
                f"give a multiple of {n_local} (pad with repeats and weight them 0)"
            )
        sharding = NamedSharding(mesh, PartitionSpec(AXIS, *([None] * (a.ndim - 1))))
        return jax.make_array_from_process_local_data(sharding, a)

    return jax.tree.map(put, local)


def replicate(mesh: Mesh, tree: Any) -> Any:
    """`tree` (parameters) copied to every device of `mesh`, for a jitted step over sharded
    records (each process gives the same values)."""
    sharding = NamedSharding(mesh, PartitionSpec())
    return jax.tree.map(
        lambda a: jax.make_array_from_process_local_data(sharding, np.asarray(a)), tree
    )
