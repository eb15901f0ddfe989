"""Data parallelism: a gradient over records split across two CPU processes joined by
`jax.distributed` equals the gradient over all of them; a missing coordinator is one clear error
within its timeout, never a hang."""

import pathlib
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jaxengine_distributed


ROOT = pathlib.Path(__file__).resolve().parents[2]
WORKER = textwrap.dedent(
    """
    import sys
    import jaxengine_distributed
    pid, port = int(sys.argv[1]), sys.argv[2]
    jaxengine_distributed.initialize(f"127.0.0.1:{port}", 2, pid, timeout_s=120)
    import jax, jax.numpy as jnp, numpy as np
    from jaxengine.cluster import data_mesh, replicate, shard_records
    mesh = data_mesh()
    X = np.random.default_rng(0).normal(size=(8, 3)); y = np.arange(8.0)
    mine = slice(4 * pid, 4 * pid + 4)  # each process holds half of the records
    Xs, ys = shard_records(mesh, (X[mine], y[mine]))
    w = replicate(mesh, np.full(3, 0.5))
    g = jax.jit(jax.grad(lambda w, X, y: jnp.mean((X @ w - y) ** 2)))(w, Xs, ys)
    print("devices", jax.device_count(), "grad", *np.asarray(g.addressable_data(0)).tolist())
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _python(*args, env=None):
    e = {"JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin", **(env or {})}
    return subprocess.Popen(
        [sys.executable, *args],
        cwd=ROOT,
        env=e,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_two_processes_give_the_gradient_over_all_records(tmp_path):
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    port = str(_free_port())
    procs = [_python(str(script), str(pid), port) for pid in (0, 1)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    X = np.random.default_rng(0).normal(size=(8, 3))
    y = np.arange(8.0)
    want = 2 * X.T @ (X @ np.full(3, 0.5) - y) / 8
    for out, _ in outs:
        words = out.split("devices")[1].split()
        assert int(words[0]) == 2  # the mesh spans both processes' devices
        np.testing.assert_allclose([float(w) for w in words[2:5]], want, rtol=1e-5)


def test_missing_coordinator_is_one_error_within_the_timeout():
    port = _free_port()  # nothing listens there
    code = (
        "import jaxengine_distributed as d\n"
        f"d.initialize('127.0.0.1:{port}', num_processes=2, process_id=1, timeout_s=2)"
    )
    p = _python("-c", code)
    _, err = p.communicate(timeout=120)
    assert p.returncode != 0
    assert f"coordinator 127.0.0.1:{port}: nothing answered for 2 s" in err
    assert "start process 0 first" in err


def test_initialize_refuses_bad_settings_and_a_started_jax():
    with pytest.raises(jaxengine_distributed.CoordinatorError, match="give host:port"):
        jaxengine_distributed.initialize("nowhere", 2, 0)
    with pytest.raises(jaxengine_distributed.CoordinatorError, match="must be in 0..1"):
        jaxengine_distributed.initialize("127.0.0.1:1", 2, 2)
    import jax

    jax.numpy.zeros(1).block_until_ready()  # jax has started in this process
    with pytest.raises(jaxengine_distributed.CoordinatorError, match="before `import jaxengine`"):
        jaxengine_distributed.initialize("127.0.0.1:1", 2, 0)
