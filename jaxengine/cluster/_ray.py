"""Batches of an operating map as Ray tasks, written by the driver into one dataset.

Each task runs exactly the batch a single process would (`je.maps.simulate_batch` on the same
points, with the driver's device count, float width and platform), so a cluster run is
bit-identical to a single-process one of the same seed. Workers return their arrays; only the
driver writes, so the nodes need no shared file system and the store has one writer. A task
whose worker dies is run again by Ray (`MAX_RETRIES`); a batch that runs out of device memory is
split in two and goes on.
"""

import os
import socket
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxengine import maps


MAX_RETRIES = 3  # reruns of a task whose worker died (Ray's own retry of system failures)
CONNECT_TIMEOUT_S = 5.0
_OOM = ("RESOURCE_EXHAUSTED", "Out of memory", "out of memory")


class ClusterError(RuntimeError):
    """A cluster run that cannot start or go on; the message names the option and the fix."""


def _ray():
    try:
        import ray
    except ImportError:
        raise ClusterError("--ray needs Ray: pip install 'jaxengine[cluster]'") from None
    return ray


def _reachable(address: str) -> None:
    """ClusterError unless something listens at a `host:port` (or `ray://host:port`) address:
    ray.init would otherwise retry an unreachable head for a minute or more."""
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise ClusterError(
            f"--ray {address}: not an address; give host:port of the head (ray start --head "
            "prints it), ray://host:port, auto (the cluster this machine joined) or local"
        )
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise ClusterError(
            f"--ray {address}: no Ray head answers at {host}:{port} ({e.strerror or e}); start "
            "one with `ray start --head`, check the address, or use --ray local"
        ) from None


def connect(address: str | None, *, num_cpus: int | None = None) -> bool:
    """Join the Ray cluster at `address` (`None` or "local": start one on this machine with
    `num_cpus` workers, default one a core). Returns whether this call started Ray (and so
    should shut it down)."""
    ray = _ray()
    if ray.is_initialized():
        return False
    kw: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    # Ray starts its processes by fork and exec, which JAX's fork warning does not tell apart.
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    if address in (None, "", "local"):
        # The local workers inherit this environment: a runtime_env would start each worker
        # through Ray's agent instead, tens of seconds more on a loaded machine. Ray's processes
        # take it at init; this process gets its own back (its later subprocesses must not
        # inherit, e.g., JAX_ENABLE_X64).
        env = worker_env()
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        try:
            ray.init(num_cpus=num_cpus, **kw)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        return True
    if address != "auto":
        _reachable(address)
    try:
        ray.init(address=address, **kw)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise ClusterError(
            f"--ray {address}: could not join the cluster ({str(e).splitlines()[0]}); start one "
            "with `ray start --head`, check the address, or use --ray local"
        ) from None
    return True


def worker_env() -> dict[str, str]:
    """The environment a task needs to run the driver's program: its device count (XLA_FLAGS),
    float width, platform and compilation cache."""
    env = {"JAX_ENABLE_X64": "1" if jax.config.jax_enable_x64 else "0"}
    env["JAX_PLATFORMS"] = jax.default_backend()
    n = jax.local_device_count()
    flags = os.environ.get("XLA_FLAGS", "")
    if jax.default_backend() == "cpu" and n > 1 and "device_count" not in flags:
        env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    elif flags:
        env["XLA_FLAGS"] = flags
    cache = jax.config.jax_compilation_cache_dir
    if cache:
        env["JAX_COMPILATION_CACHE_DIR"] = str(cache)
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(
            jax.config.jax_persistent_cache_min_compile_time_secs
        )
    # The test hooks (a slow batch to kill a worker in) reach the workers too.
    env.update({k: v for k, v in os.environ.items() if k.startswith("JAXENGINE_TEST_")})
    return env


def _is_oom(e: BaseException) -> bool:
    return any(word in str(e) for word in _OOM)


def _task(spec, ops, indices, n_cycles, seed, sensors, options, program_dir):
    """One batch on a worker: `("ok", result, sensor_outputs)` or `("oom", message)`."""
    pids = os.environ.get("JAXENGINE_TEST_TASK_PIDS")
    if pids:  # the kill-a-worker test: which process runs which batch
        name = f"{os.getpid()}-{int(indices[0])}-{len(indices)}-{time.time_ns()}"
        with open(os.path.join(pids, name), "w"):
            pass
    oom_above = int(os.environ.get("JAXENGINE_TEST_OOM_ABOVE", "0") or 0)
    try:
        if oom_above and len(indices) > oom_above:  # what a device out of memory raises
            raise MemoryError(f"RESOURCE_EXHAUSTED: Out of memory ({len(indices)} points)")
        res, out = maps.simulate_batch(
            spec,
            ops,
            n_cycles=n_cycles,
            seed=seed,
            indices=indices,
            sensors=sensors,
            program_dir=program_dir,
            **options,
        )
        res, out = jax.device_get((res, out))
    except Exception as e:
        if _is_oom(e):
            return ("oom", str(e).splitlines()[0])
        raise
    if os.environ.get("JAXENGINE_TEST_SLOW_BATCH"):
        time.sleep(float(os.environ["JAXENGINE_TEST_SLOW_BATCH"]))
    return ("ok", res, out)


def run_on_ray(
    spec,
    ops,
    batches: list[tuple[dict[str, Any], np.ndarray]],
    write: Callable[[np.ndarray, Any, dict[str, Any]], None],
    *,
    n_cycles: int,
    seed: int,
    sensors=None,
    program_dir=None,
    address: str | None = None,
    num_cpus: int | None = None,
    in_flight: int | None = None,
    log: Callable[[str], None] = lambda s: print(s, file=sys.stderr),
) -> int:
    """Run `batches` (`(simulate options, point indices)` each) as Ray tasks and `write(indices,
    result, sensor_outputs)` each as it arrives, on this process; returns the tasks run.

    **Arguments:**
    - `spec`, `ops`: the engine and the whole map (`je.OperatingPoint`, `[n_ops]`).
    - `n_cycles`, `seed`, `sensors`, `program_dir`: as for `je.maps.simulate_batch`.
    - `address`: the Ray head (`host:port`, `ray://host:port`, `auto`); None or "local": a local
      cluster of `num_cpus` workers (default one a core).
    - `in_flight`: batches submitted at once (default two a worker: results wait in Ray's object
      store while the driver writes).

    **Raises:** `ClusterError` for an unreachable head, a batch that failed `MAX_RETRIES` times,
    or one point that does not fit in device memory.

    !!! example
        ```python
        from jaxengine.cluster import run_on_ray
        ops = je.maps.grid(speed_rpm=[1500.0, 3000.0])
        out = {}  # each worker runs je.maps.simulate_batch(...) on its batch
        run_on_ray(je.presets.get("si-1cyl"), ops, [({}, np.arange(2))],
                   lambda idx, res, sens: out.update(imep=res.imep_pa), n_cycles=2, seed=0)
        ```
    """
    ray = _ray()
    inherit = address in (None, "", "local") and not ray.is_initialized()
    started = connect(address, num_cpus=num_cpus)
    try:
        task = ray.remote(max_retries=MAX_RETRIES, num_cpus=1)(_task)
        if not inherit:  # workers of another machine or of a cluster started elsewhere
            task = task.options(runtime_env={"env_vars": worker_env()})
        workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        window = in_flight or 2 * workers
        all_ops = jax.tree.map(jnp.atleast_1d, ops)  # as iterate_batches takes them
        spec_ref = ray.put(spec)
        queue = deque((dict(o), np.asarray(i)) for o, i in batches if len(i))
        running: dict[Any, tuple[dict[str, Any], np.ndarray]] = {}
        n_tasks = 0
        while queue or running:
            while queue and len(running) < window:
                opts, idx = queue.popleft()
                sub = maps.index(all_ops, idx)
                ref = task.remote(spec_ref, sub, idx, n_cycles, seed, sensors, opts, program_dir)
                running[ref] = (opts, idx)
                n_tasks += 1
            (ref,), _ = ray.wait(list(running), num_returns=1)
            opts, idx = running.pop(ref)
            try:
                out = ray.get(ref)
            except ray.exceptions.RayError as e:
                raise ClusterError(
                    f"the batch of operating points {int(idx[0])}..{int(idx[-1])} failed "
                    f"{MAX_RETRIES + 1} times ({type(e).__name__}: {str(e).splitlines()[0]}); "
                    "the finished batches are kept: rerun with --resume"
                ) from None
            if out[0] == "oom":
                if len(idx) == 1:
                    raise ClusterError(
                        f"operating point {int(idx[0])} alone does not fit in device memory "
                        f"({out[1]}); give fewer --cycles or a coarser --output-step"
                    )
                half = len(idx) // 2
                queue.extendleft([(opts, idx[half:]), (opts, idx[:half])])
                log(
                    f"note: the batch of {len(idx)} points from {int(idx[0])} ran out of device "
                    f"memory; running it as {half} + {len(idx) - half}"
                )
                continue
            write(idx, out[1], out[2])
        return n_tasks
    finally:
        if started:
            ray.shutdown()
