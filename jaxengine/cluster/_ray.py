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
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental.compilation_cache import compilation_cache

import jaxengine_ray
from jaxengine import maps


_IMPORTED = time.time()  # when this module was imported (jaxengine and jax before it)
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
    if address in (None, "", "local") and jaxengine_ray.wait_local():
        return True  # started ahead, while jaxengine imported (the console command)
    if ray.is_initialized():
        return False
    kw: dict[str, Any] = dict(jaxengine_ray.INIT_OPTIONS)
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


def _process_start() -> float:
    """When this process started (s since the epoch; 0 where /proc does not say)."""
    try:
        with open("/proc/self/stat") as f:
            ticks = int(f.read().rpartition(")")[2].split()[19])
        with open("/proc/stat") as f:
            boot = next(int(line.split()[1]) for line in f if line.startswith("btime"))
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, StopIteration):
        return 0.0


class _CompileCount:
    """Persistent-cache hits and misses, and seconds spent compiling, while in a `with`."""

    def __enter__(self):
        self.counts = {"cache_hits": 0, "cache_misses": 0, "compile_s": 0.0, "cache_read_s": 0.0}
        jax.monitoring.register_event_listener(self._event)
        jax.monitoring.register_event_duration_secs_listener(self._duration)
        return self.counts

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_listener(self._event)
        jax.monitoring.unregister_event_duration_listener(self._duration)

    def _event(self, event, **_):
        for key in ("cache_hits", "cache_misses"):
            if event.endswith(key):
                self.counts[key] += 1

    def _duration(self, event, seconds, **_):
        if event.endswith("backend_compile_duration"):
            self.counts["compile_s"] += seconds
        elif event.endswith("cache_retrieval_time_sec"):
            self.counts["cache_read_s"] += seconds


def _take_settings(settings: dict[str, str]) -> None:
    """This worker on the driver's float width and compilation cache (`worker_env`), or a
    ClusterError where its devices differ (the batch would not be the driver's program)."""
    x64 = settings.get("JAX_ENABLE_X64") == "1"
    if bool(jax.config.jax_enable_x64) != x64:
        jax.config.update("jax_enable_x64", x64)
    cache = settings.get("JAX_COMPILATION_CACHE_DIR")
    if cache and jax.config.jax_compilation_cache_dir != cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update(
            "jax_persistent_cache_min_compile_time_secs",
            float(settings.get("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", 1.0)),
        )
        compilation_cache.reset_cache()  # a cache opened before (or none) reads the new folder
    mine = f"{jax.default_backend()}:{jax.local_device_count()}"
    if settings.get("devices", mine) != mine:
        raise ClusterError(
            f"a worker has the devices {mine} but the driver {settings['devices']}: start the "
            "workers with the driver's JAX_PLATFORMS and XLA_FLAGS"
        )


def _task(spec, ops, indices, n_cycles, seed, sensors, options, program_dir, settings):
    """One batch on a worker: `("ok", result, sensor_outputs, timings)` or `("oom", message)`;
    `timings`: when the worker started and imported, and how long the batch took (s)."""
    t0 = time.time()
    _take_settings(settings)
    pids = os.environ.get("JAXENGINE_TEST_TASK_PIDS")
    if pids:  # the kill-a-worker test: which process runs which batch
        name = f"{os.getpid()}-{int(indices[0])}-{len(indices)}-{time.time_ns()}"
        with open(os.path.join(pids, name), "w"):
            pass
    oom_above = int(os.environ.get("JAXENGINE_TEST_OOM_ABOVE", "0") or 0)
    try:
        if oom_above and len(indices) > oom_above:  # what a device out of memory raises
            raise MemoryError(f"RESOURCE_EXHAUSTED: Out of memory ({len(indices)} points)")
        with _CompileCount() as compiled:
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
        t1 = time.time()
        res, out = jax.device_get((res, out))
    except Exception as e:
        if _is_oom(e):
            return ("oom", str(e).splitlines()[0])
        raise
    if os.environ.get("JAXENGINE_TEST_SLOW_BATCH"):
        time.sleep(float(os.environ["JAXENGINE_TEST_SLOW_BATCH"]))
    t2 = time.time()
    times = dict(
        pid=os.getpid(),
        process_start=_process_start(),
        module_imported=_IMPORTED,
        task_start=t0,
        compute_s=t1 - t0,
        fetch_s=t2 - t1,
        task_end=time.time(),
        **compiled,
    )
    return ("ok", res, out, times)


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
    on_event: Callable[..., None] = lambda event, **values: None,
    stop_behind: bool = False,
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
    - `on_event`: called `(event, **values)` as the run goes (`ray_started`, `submitted`,
      `received` with the worker's timings, `ray_stopped`; times in s since the epoch).
    - `stop_behind`: a cluster started here stops in a thread of its own after the return (the
      process exits once it has stopped), not before it: a command's last output goes first.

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
    t = time.time()
    ray = _ray()
    t_imported = time.time()
    started = connect(address, num_cpus=num_cpus)
    on_event("ray_started", import_s=t_imported - t, init_s=time.time() - t_imported)
    try:
        task = ray.remote(max_retries=MAX_RETRIES, num_cpus=1)(_task)
        settings = worker_env()
        if not (started and address in (None, "", "local")):
            # Workers of another machine or of a cluster started elsewhere: they start with
            # the driver's settings; local ones inherit them, or take them with the task.
            task = task.options(runtime_env={"env_vars": dict(settings)})
        settings["devices"] = f"{jax.default_backend()}:{jax.local_device_count()}"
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
                ref = task.remote(
                    spec_ref, sub, idx, n_cycles, seed, sensors, opts, program_dir, settings
                )
                running[ref] = (opts, idx)
                n_tasks += 1
                on_event("submitted", first=int(idx[0]), points=len(idx))
            (ref,), _ = ray.wait(list(running), num_returns=1)
            t_ready = time.time()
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
            on_event("received", first=int(idx[0]), ready=t_ready, got=time.time(), **out[3])
            write(idx, out[1], out[2])
        return n_tasks
    finally:
        if started and stop_behind:  # the caller's work goes on; the process waits at exit
            threading.Thread(target=_stop, args=(on_event,), name="ray-stop").start()
        elif started:
            _stop(on_event)


def _stop(on_event: Callable[..., None]) -> None:
    t = time.time()
    _ray().shutdown()
    on_event("ray_stopped", shutdown_s=time.time() - t)
