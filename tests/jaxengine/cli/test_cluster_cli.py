"""`jaxengine simulate --ray`: a local cluster with a worker killed mid-run, and batches that run
out of device memory, give the single-process file to the bit; an unreachable head is one error."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest


pytest.importorskip("ray")
zarr = pytest.importorskip("zarr")
APP = "from jaxengine.cli import app; app()"
# The console command: `simulate --ray local` starts its cluster before jaxengine imports.
CONSOLE = "import jaxengine_start; jaxengine_start.main()"
SMALL = [
    "simulate",
    "--engine",
    "si-1cyl",
    "--speed",
    "1500,2500",
    "--intake-pressure",
    "0.6,0.9",
    "--cycles",
    "2",
    "--step",
    "1",
    "--output-step",
    "2",
    "--warmup-cycles",
    "1",
    "--seed",
    "7",
]


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    e = dict(os.environ, JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu")
    e["JAX_COMPILATION_CACHE_DIR"] = str(tmp_path_factory.mktemp("jax-cache"))
    for k in [k for k in e if k.startswith("JAXENGINE_TEST_")]:
        e.pop(k)
    # Ray's object store at 1 GB: the machine's memory is shared.
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    e["RAY_DEFAULT_OBJECT_STORE_MEMORY_PROPORTION"] = f"{min(0.3, 1e9 / memory):.4f}"
    return e


def _popen(args, env, app=APP):
    return subprocess.Popen(
        [sys.executable, "-c", app, *map(str, args)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_head_is_one_error_and_writes_nothing(tmp_path, env):
    out = tmp_path / "run.zarr"
    p = _popen([*SMALL, "--out", out, "--ray", f"127.0.0.1:{_free_port()}"], env)
    _, err = p.communicate(timeout=300)
    assert p.returncode != 0 and "no Ray head answers at 127.0.0.1" in err, err[-2000:]
    assert "Traceback" not in err and not out.exists()
    p = _popen([*SMALL, "--out", out, "--ray", "nowhere"], env)
    _, err = p.communicate(timeout=300)
    assert p.returncode != 0 and "--ray nowhere: not an address" in err, err[-2000:]


@pytest.mark.slow  # a local Ray cluster and its workers start in ~30 s on 2 quiet cores
def test_killed_worker_and_split_batches_give_the_single_process_file(tmp_path, env):
    ref = tmp_path / "ref.h5"
    p = _popen([*SMALL, "--batch-size", "1", "--out", ref], env, CONSOLE)
    _, err = p.communicate(timeout=600)
    assert p.returncode == 0, err[-3000:]
    pids, timings = tmp_path / "pids", tmp_path / "timings.jsonl"
    pids.mkdir()
    run_env = dict(
        env,
        JAXENGINE_TEST_TASK_PIDS=str(pids),
        JAXENGINE_TEST_SLOW_BATCH="3",  # each task waits, so a worker can be killed in one
        JAXENGINE_TEST_OOM_ABOVE="1",  # batches of 2 run out of "device memory": split in 1 + 1
        JAXENGINE_TIMINGS=str(timings),
    )
    out = tmp_path / "run.zarr"
    p = _popen([*SMALL, "--batch-size", "2", "--out", out, "--ray", "local"], run_env, CONSOLE)
    killed, deadline = None, time.time() + 500
    while killed is None and time.time() < deadline and p.poll() is None:
        time.sleep(0.2)
        started = sorted(pids.iterdir())
        # A task of one point (after the split) is computing or waiting: kill its worker.
        for f in started:
            pid = int(f.name.split("-")[0])
            if sum(g.name.startswith(f"{pid}-") for g in started) >= 2:
                os.kill(pid, signal.SIGKILL)
                killed = pid
                break
    assert killed is not None, "no worker could be killed: " + p.communicate()[1][-3000:]
    _, err = p.communicate(timeout=600)
    assert p.returncode == 0, err[-3000:]
    assert "ran out of device memory; running it as 1 + 1" in err
    # Nothing lost, nothing written twice: each point's batch was written once.
    events = [json.loads(line) for line in timings.read_text().splitlines()]
    assert sum(e["points"] for e in events if e["event"] == "batch_written") == 4
    z = zarr.open_group(out, mode="r")
    assert np.asarray(z["done"][...]).all()
    with h5py.File(ref) as f:
        names = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        for n in names:
            if n != "spec":
                np.testing.assert_array_equal(np.asarray(z[n][...]), f[n][()], err_msg=n)


def test_ray_batches_are_those_of_one_process_on_what_is_pending():
    """A resumed run's pending points, grouped by the speed's step and cut into batches as
    run_batches cuts them (so each task runs the single-process program)."""
    import jaxengine as je
    from jaxengine.cli.simulate_ray import plan_batches

    ops = je.maps.grid(speed_rpm=[1500.0, 2500.0], afr=[13.0, 14.0, 15.0])  # 1500 rpm: 0.5 deg
    slow = np.flatnonzero(np.asarray(ops.speed_rpm) < 2000)
    pending = np.array([0, 1, 3, 4, 5])
    batches = plan_batches(ops, pending, n_cycles=2, batch_size=2, options={})
    got = sorted((o["step_deg"], tuple(int(i) for i in idx)) for o, idx in batches)
    want_slow = [int(i) for i in pending if i in slow]
    want_fast = [int(i) for i in pending if i not in slow]
    want = [(0.5, tuple(want_slow[k : k + 2])) for k in range(0, len(want_slow), 2)]
    want += [(1.0, tuple(want_fast[k : k + 2])) for k in range(0, len(want_fast), 2)]
    assert got == sorted(want)


def test_the_console_command_starts_a_local_cluster_ahead_only_for_simulate_ray_local():
    import jaxengine_ray
    from jaxengine_start import ray_local

    assert ray_local(["simulate", "--out", "a.zarr", "--ray", "local"])
    assert ray_local(["--no-cache", "simulate", "--ray=local", "--out", "a.zarr"])
    assert not ray_local(["simulate", "--out", "a.zarr", "--ray", "10.0.0.1:6379"])
    assert not ray_local(["simulate", "--out", "a.zarr"])
    assert not ray_local(["fit", "--ray", "local"])
    assert jaxengine_ray.wait_local() is None  # nothing started ahead in this process
