"""Run an operating map in batches: vmap over operating points, sharded over devices where several exist.

Every operating point's key is `jax.random.fold_in(jax.random.key(seed), index)` (its index in the
whole map), and its sensors' key is that key folded with `SENSOR_STREAM`, so the draws, and hence
the signals, do not depend on the batch size, on sharding or on which batches a resumed run redoes.
"""

from collections.abc import Callable, Iterator
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .._operating_point import OperatingPoint, check_operating_point
from ._design import index as _take, n_points


SENSOR_STREAM = 0x53454E53  # "SENS": the sensors' key stream, apart from the simulator's
Sensors = Callable[[Any, jax.Array], dict[str, Any]]


def op_key(seed: int, index) -> jax.Array:
    """The key of operating point `index` of a run with `seed`."""
    return jax.random.fold_in(jax.random.key(seed), index)


def op_keys(seed: int, indices) -> jax.Array:
    """Keys for operating points `indices` (`op_key` for each)."""
    idx = jnp.asarray(np.asarray(indices, np.uint32))
    return jax.vmap(lambda i: op_key(seed, i))(idx)


@eqx.filter_jit
def _batch(spec, ops, keys, n_cycles: int, options: dict, sensors: Sensors | None):
    import jaxengine as je  # at trace time: jaxengine imports this package

    def one(op, key):
        res = je.simulate(spec, op, n_cycles=n_cycles, key=key, **options)
        out = sensors(res, jax.random.fold_in(key, SENSOR_STREAM)) if sensors is not None else {}
        return res, out

    return jax.vmap(one)(ops, keys)


def _pad(ops: OperatingPoint, indices: np.ndarray, size: int):
    n = len(indices)
    if n == size:
        return ops, indices
    fill = np.concatenate([np.arange(n), np.full(size - n, n - 1)])
    return _take(ops, fill), indices[fill]


def _mesh(shard: bool | None) -> Mesh | None:
    n_dev = jax.device_count()
    if shard is False or (shard is None and n_dev == 1):
        return None
    return Mesh(np.array(jax.devices()), ("ops",))


def simulate_batch(
    spec,
    ops: OperatingPoint,
    *,
    n_cycles: int,
    seed: int,
    indices=None,
    sensors: Sensors | None = None,
    shard: bool | None = None,
    pad_to: int | None = None,
    **options,
):
    """Simulate a batch of operating points (one compiled vmap), keys from `(seed, index)`.

    **Arguments:**
    - `spec`, `ops`: the engine and an `OperatingPoint` batch.
    - `n_cycles`, `options`: passed to `je.simulate` (`step_deg=`, `warmup_cycles=`, ...).
    - `seed`, `indices`: the run's seed and these points' indices in the run (default
      `0..len(ops)-1`); they fix each point's key.
    - `sensors`: `sensors(res, key) -> {name: output Module}`, traced per operating point; if it
      has a `finish(batch_result, outputs)` method, that runs on the host after each batch
      (`je.maps.DatasetSensors` is the dataset default).
    - `shard`: split the batch over all devices with `jax.sharding` (default: when there are
      several); the batch is padded to a multiple of the device count.
    - `pad_to`: pad the batch to this size (so the last, short batch reuses the compiled one).

    **Returns:** `(result, sensor_outputs)`, each with a leading `[len(ops)]` axis.

    !!! example
        ```python
        ops = je.maps.grid(speed_rpm=[1500, 3000], intake_pressure_bar=[0.5, 0.9])
        res, _ = je.maps.simulate_batch(spec, ops, n_cycles=10, seed=0)
        res.imep_pa.shape   # (4, 10, n_cyl)
        ```
    """
    check_operating_point(ops)
    n = n_points(ops)
    indices = np.arange(n) if indices is None else np.asarray(indices)
    if len(indices) != n:
        raise ValueError(f"indices has {len(indices)} entries but ops has {n} operating points; give one each.")
    mesh = _mesh(shard)
    size = max(n, pad_to or 0)
    if mesh is not None:
        size = -(-size // mesh.size) * mesh.size
    ops_p, idx_p = _pad(jax.tree.map(jnp.atleast_1d, ops), indices, size)
    keys = op_keys(seed, idx_p)
    if mesh is not None:
        sharding = NamedSharding(mesh, PartitionSpec("ops"))
        ops_p, keys = jax.device_put((ops_p, keys), sharding)
    res, out = _batch(spec, ops_p, keys, int(n_cycles), dict(options), sensors)
    if size != n:
        res, out = jax.tree.map(lambda x: x[:n], (res, out))
    if hasattr(sensors, "finish"):
        res = jax.device_get(res)
        out = sensors.finish(res, jax.device_get(out))
    return res, out


def iterate_batches(
    spec,
    ops: OperatingPoint,
    *,
    n_cycles: int,
    seed: int,
    batch_size: int = 64,
    indices=None,
    sensors: Sensors | None = None,
    shard: bool | None = None,
    **options,
) -> Iterator[tuple[np.ndarray, Any, dict[str, Any]]]:
    """Yield `(indices, result, sensor_outputs)` batch by batch over the operating points `indices`.

    `indices` (default all) are the points still to run, e.g. `DatasetWriter.pending()`; every
    batch has `batch_size` points but the last, which is padded so that one compile serves all.

    !!! example
        ```python
        for idx, res, sens in je.maps.iterate_batches(spec, ops, n_cycles=20, seed=0, batch_size=16):
            print(idx, res.imep_pa.mean())
        ```
    """
    if int(batch_size) < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}.")
    n = n_points(ops)
    todo = np.arange(n) if indices is None else np.sort(np.asarray(indices, int))
    check_operating_point(_take(jax.tree.map(jnp.atleast_1d, ops), todo))
    bs = min(int(batch_size), max(len(todo), 1))
    for start in range(0, len(todo), bs):
        idx = todo[start:start + bs]
        sub = _take(jax.tree.map(jnp.atleast_1d, ops), idx)
        res, out = simulate_batch(spec, sub, n_cycles=n_cycles, seed=seed, indices=idx, sensors=sensors,
                                  shard=shard, pad_to=bs, **options)
        yield idx, res, out


def run(spec, ops: OperatingPoint, *, n_cycles: int, seed: int, batch_size: int = 64,
        sensors: Sensors | None = None, shard: bool | None = None, **options):
    """Simulate a whole map in batches and return `(result, sensor_outputs)` over all its points.

    !!! example
        ```python
        res, sens = je.maps.run(spec, je.maps.grid(speed_rpm=[1000, 2000, 4000]), n_cycles=10, seed=0)
        ```
    """
    parts = [jax.device_get(b[1:]) for b in iterate_batches(
        spec, ops, n_cycles=n_cycles, seed=seed, batch_size=batch_size, sensors=sensors, shard=shard, **options)]
    return jax.tree.map(lambda *xs: np.concatenate(xs), *parts)
