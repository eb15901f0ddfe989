"""Data parallelism over every device: one `jax.sharding` mesh over the local devices, or over
the devices of several processes joined by `jax.distributed` (`jaxengine_distributed.initialize`,
called before `import jaxengine`).

A fit or a training whose loss is a mean over records splits the records along the mesh's one
axis; `jax.jit` then computes each device's share and sums the gradients across devices (and
processes) itself, so the same code runs on one CPU, on the cores of a machine and on a cluster.
"""

from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ._ray import ClusterError


AXIS = "data"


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
