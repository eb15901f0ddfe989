"""Beyond one machine: operating maps as Ray tasks, data-parallel steps over a device mesh.

Needs the `cluster` extra (`pip install 'jaxengine[cluster]'`: Ray, Zarr, xarray).

!!! example
    ```bash
    jaxengine simulate --map big.toml --out run.zarr --ray local     # a local Ray cluster
    jaxengine simulate --map big.toml --out run.zarr --ray 10.0.0.1:6379 --resume
    ```

Several processes (`jax.distributed`): `jaxengine_distributed.initialize(...)` in each, before
`import jaxengine`; then `data_mesh()` spans the devices of all of them.
"""

from ._distributed import (
    AXIS as AXIS,
    data_mesh as data_mesh,
    replicate as replicate,
    shard_records as shard_records,
)
from ._ray import (
    MAX_RETRIES as MAX_RETRIES,
    ClusterError as ClusterError,
    connect as connect,
    run_on_ray as run_on_ray,
    worker_env as worker_env,
)
