"""Run an operating map in batches: vmap over operating points, sharded where there are devices.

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

from jaxengine.simulator import simulate
from jaxengine.simulator.operating_point import OperatingPoint, check_operating_point

from ._design import index as _take, n_points
from ._program import StoredProgram


SENSOR_STREAM = 0x53454E53  # "SENS": the sensors' key stream, apart from the simulator's
# The widest compiled vmap (points per device): each of the ~170 kernels of a step then works on
# more points per launch (benchmarks/simulate_throughput.py: 25 points a device 1,400 cycles/s,
# 250 points 2,500 cycles/s at 2000 rpm).
LANES = 256
# The vmap widths a chunk is padded to (per device): a map of 7 points and one of 9 run the same
# compiled program, and a small map or a batch's remainder does not pay for 256 lanes.
BUCKETS = (16, 32, 64, 128, 256)
Sensors = Callable[[Any, jax.Array], dict[str, Any]]


def op_key(seed: int, index) -> jax.Array:
    """The key of operating point `index` of a run with `seed`."""
    return jax.random.fold_in(jax.random.key(seed), index)


def op_keys(seed: int, indices) -> jax.Array:
    """Keys for operating points `indices` (`op_key` for each)."""
    idx = jnp.asarray(np.asarray(indices, np.uint32))
    return jax.vmap(lambda i: op_key(seed, i))(idx)


def _batch_body(
    spec, ops, keys, n_cycles: int, options: dict, sensors: Sensors | None, mesh: Mesh | None
):
    def one(op, key):
        res = simulate(spec, op, n_cycles=n_cycles, key=key, **options)
        out = sensors(res, jax.random.fold_in(key, SENSOR_STREAM)) if sensors is not None else {}
        return res, out

    if mesh is None:
        return jax.vmap(one)(ops, keys)
    # shard_map, not automatic partitioning: each device then runs exactly the unsharded program
    # on its `lanes` points, so sharded results equal unsharded ones to the bit.
    local = lambda s, o, k: jax.vmap(lambda o1, k1: one_with(s, o1, k1))(o, k)

    def one_with(s, op, key):
        res = simulate(s, op, n_cycles=n_cycles, key=key, **options)
        out = sensors(res, jax.random.fold_in(key, SENSOR_STREAM)) if sensors is not None else {}
        return res, out

    return jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(PartitionSpec(), PartitionSpec("ops"), PartitionSpec("ops")),
        out_specs=PartitionSpec("ops"),
        check_vma=False,
    )(spec, ops, keys)


_batch = eqx.filter_jit(_batch_body)


def lane_width(n: int, lanes: int = LANES, n_devices: int = 1) -> int:
    """The compiled vmap width per device for a batch of `n` points: the smallest of `BUCKETS`
    that holds them (at most `lanes`; `lanes` itself when it is below or between the buckets).

    !!! example
        ```python
        from jaxengine.maps import lane_width
        lane_width(7), lane_width(9), lane_width(100), lane_width(5000)   # 16, 16, 128, 256
        ```
    """
    per_device = -(-max(int(n), 1) // int(n_devices))
    for b in BUCKETS:
        if b >= per_device and b <= lanes:
            return b
    return int(lanes)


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


def _program(n_cycles, options, sensors, mesh, program_dir):
    """The batch as a function of `(spec, ops, key_data)`: jitted, or kept in `program_dir`."""
    if program_dir is None:
        return lambda s, o, k: _batch(s, o, k, n_cycles, options, sensors, mesh)
    static = ("batch", n_cycles, repr(sorted(options.items())), repr(sensors), mesh is not None)
    cache = _PROGRAMS.setdefault((static, str(program_dir)), None)
    if cache is None:
        body = lambda s, o, k: _batch_body(
            s, o, jax.random.wrap_key_data(k), n_cycles, options, sensors, mesh
        )
        cache = _PROGRAMS[(static, str(program_dir))] = StoredProgram(
            body, static=static, folder=program_dir
        )
    return lambda s, o, k: cache(s, o, jax.random.key_data(k))


_PROGRAMS: dict = {}


def dispatch_batch(
    spec,
    ops: OperatingPoint,
    *,
    n_cycles: int,
    seed: int,
    indices=None,
    sensors: Sensors | None = None,
    shard: bool | None = None,
    lanes: int = LANES,
    program_dir=None,
    **options,
) -> Callable[[], tuple[Any, Any]]:
    """Start `simulate_batch` and return a callable that waits for it and gives its result.

    The computation runs while the caller does other work (writing the previous batch):
    JAX dispatches asynchronously, and only the returned callable waits.
    """
    check_operating_point(ops)
    n = n_points(ops)
    indices = np.arange(n) if indices is None else np.asarray(indices)
    if len(indices) != n:
        raise ValueError(
            f"indices has {len(indices)} entries but ops has {n} operating points; give one each."
        )
    if int(lanes) < 1:
        raise ValueError(f"lanes must be >= 1, got {lanes}.")
    mesh = _mesh(shard)
    n_dev = mesh.size if mesh is not None else 1
    all_ops = jax.tree.map(jnp.atleast_1d, ops)
    run = _program(int(n_cycles), dict(options), sensors, mesh, program_dir)
    parts, start = [], 0
    while start < n:
        # Full-width chunks, then the rest in the smallest bucket that holds it.
        width = lane_width(n - start, int(lanes), n_dev) * n_dev
        take = min(width, n - start)
        sub, idx = _pad(_take(all_ops, slice(start, start + take)), indices[start:][:take], width)
        keys = op_keys(seed, idx)
        if mesh is not None:
            sub, keys = jax.device_put((sub, keys), NamedSharding(mesh, PartitionSpec("ops")))
        parts.append((take, run(spec, sub, keys)))
        start += take

    def result():
        # The padding (copies of a chunk's last point) is dropped before anyone sees it.
        trimmed = [jax.tree.map(lambda x, k=k: x[:k], p) for k, p in parts]
        if len(trimmed) == 1:
            res, out = trimmed[0]
        else:
            res, out = jax.tree.map(
                lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *trimmed
            )
        finish = getattr(sensors, "finish", None)
        if finish is not None:
            out = finish(res, jax.device_get(out))
        return res, out

    return result


def simulate_batch(
    spec,
    ops: OperatingPoint,
    *,
    n_cycles: int,
    seed: int,
    indices=None,
    sensors: Sensors | None = None,
    shard: bool | None = None,
    lanes: int = LANES,
    program_dir=None,
    **options,
):
    """Simulate a batch of operating points, keys from `(seed, index)`.

    The points run in chunks of `lanes` per device, the rest in the smallest bucket that holds
    it (`lane_width`: 16, 32, 64, 128 or 256 per device), each chunk padded with copies of its
    last point that are dropped before returning; batches of 7 and 9 points thus run one
    program. A point's key depends only on its index, so its draws do not depend on the batch.

    **Arguments:**
    - `spec`, `ops`: the engine and an `OperatingPoint` batch.
    - `n_cycles`, `options`: passed to `je.simulate` (`step_deg=`, `warmup_cycles=`, ...).
    - `seed`, `indices`: the run's seed and these points' indices in the run (default
      `0..len(ops)-1`); they fix each point's key.
    - `sensors`: `sensors(res, key) -> {name: output Module}`, traced per operating point; if it
      has a `finish(batch_result, outputs)` method, that runs on the host after each batch
      (`je.maps.DatasetSensors` is the dataset default).
    - `shard`: split each call over all devices with `jax.sharding` (default: when there are
      several), up to `lanes` points per device.
    - `lanes`: the widest compiled vmap per device (default `LANES` = 256).
    - `program_dir`: a folder that keeps the traced program between runs (`StoredProgram`):
      a repeat run of the same shapes skips tracing. None (default): traced in every process.

    **Returns:** `(result, sensor_outputs)`, each with a leading `[len(ops)]` axis.

    !!! example
        ```python
        import jaxengine as je
        spec = je.presets.get("dmb-i4")
        ops = je.maps.grid(speed_rpm=[1500, 3000], intake_pressure_bar=[0.5, 0.9])
        res, _ = je.maps.simulate_batch(spec, ops, n_cycles=2, seed=0)
        res.imep_pa.shape   # (4, 2, 4): points, cycles, cylinders
        ```
    """
    return dispatch_batch(
        spec,
        ops,
        n_cycles=n_cycles,
        seed=seed,
        indices=indices,
        sensors=sensors,
        shard=shard,
        lanes=lanes,
        program_dir=program_dir,
        **options,
    )()


def iterate_batches(
    spec,
    ops: OperatingPoint,
    *,
    n_cycles: int,
    seed: int,
    batch_size: int = LANES,
    indices=None,
    sensors: Sensors | None = None,
    shard: bool | None = None,
    **options,
) -> Iterator[tuple[np.ndarray, Any, dict[str, Any]]]:
    """Yield `(indices, result, sensor_outputs)` batch by batch over the operating points `indices`.

    `indices` (default all) are the points still to run, e.g. `DatasetWriter.pending()`. Batches
    are what is written at a time. The next batch is started before one is yielded, so writing
    it overlaps computing the next. `options` go to `simulate_batch` (`lanes=`, `program_dir=`,
    `step_deg=`, ...).

    !!! example
        ```python
        for idx, res, sens in je.maps.iterate_batches(spec, ops, n_cycles=2, seed=0,
                                                      batch_size=2):
            print(idx, res.imep_pa.mean())
        ```
    """
    if int(batch_size) < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}.")
    n = n_points(ops)
    todo = np.arange(n) if indices is None else np.sort(np.asarray(indices, int))
    all_ops = jax.tree.map(jnp.atleast_1d, ops)
    check_operating_point(_take(all_ops, todo))
    bs = min(int(batch_size), max(len(todo), 1))
    chunks = [todo[start : start + bs] for start in range(0, len(todo), bs)]

    def start(idx):
        sub = _take(all_ops, idx)
        kw = dict(n_cycles=n_cycles, seed=seed, indices=idx, sensors=sensors, shard=shard)
        return dispatch_batch(spec, sub, **kw, **options)

    pending = start(chunks[0]) if chunks else None
    for k, idx in enumerate(chunks):
        following = start(chunks[k + 1]) if k + 1 < len(chunks) else None
        res, out = pending()  # type: ignore[misc]
        yield idx, res, out
        pending = following


def run(
    spec,
    ops: OperatingPoint,
    *,
    n_cycles: int,
    seed: int,
    batch_size: int = LANES,
    sensors: Sensors | None = None,
    shard: bool | None = None,
    **options,
):
    """Simulate a whole map in batches and return `(result, sensor_outputs)` over all its points.

    !!! example
        ```python
        ops = je.maps.grid(speed_rpm=[1000, 2000, 4000])
        res, sens = je.maps.run(spec, ops, n_cycles=2, seed=0)
        ```
    """
    parts = [
        jax.device_get(b[1:])
        for b in iterate_batches(
            spec,
            ops,
            n_cycles=n_cycles,
            seed=seed,
            batch_size=batch_size,
            sensors=sensors,
            shard=shard,
            **options,
        )
    ]
    return jax.tree.map(lambda *xs: np.concatenate(xs), *parts)
