"""Bucketed batches: 7 and 9 points run one traced program, with the results of unpadded runs;
the program kept on disk gives the jitted program's results."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxengine as je
from jaxengine import maps


def test_lane_width_buckets():
    assert [maps.lane_width(n) for n in (1, 7, 9, 16, 17, 64, 65, 256, 5000)] == [
        16, 16, 16, 16, 32, 64, 128, 256, 256,
    ]  # fmt: skip
    assert maps.lane_width(9, n_devices=2) == 16  # 5 per device
    assert maps.lane_width(40, lanes=32) == 32  # at most the cap
    assert maps.lane_width(40, lanes=48) == 48  # a cap between buckets is used as it is
    assert maps.lane_width(3, lanes=8) == 8  # below the smallest bucket: the cap


def test_stored_program_round_trip(tmp_path):
    calls = []

    def fn(x, y):
        calls.append(1)  # counts traces
        return {"s": x + y["a"], "p": x * y["a"]}

    x, y = jnp.arange(3.0), {"a": jnp.full(3, 2.0)}
    first = maps.StoredProgram(fn, static="v1", folder=tmp_path)
    out = first(x, y)
    assert len(calls) == 1 and first.hits == 0
    again = maps.StoredProgram(fn, static="v1", folder=tmp_path)
    out2 = again(x, y)
    assert len(calls) == 1 and again.hits == 1, "the second instance must load, not trace"
    np.testing.assert_array_equal(out2["s"], out["s"])
    np.testing.assert_array_equal(out2["p"], [0.0, 2.0, 4.0])
    maps.StoredProgram(fn, static="v2", folder=tmp_path)(x, y)  # another setting: a new program
    maps.StoredProgram(fn, static="v1", folder=tmp_path)(x[:2], {"a": y["a"][:2]})  # other shape
    assert len(calls) == 3 and len(list(tmp_path.glob("*.jaxexport"))) == 3


def test_stored_program_ignores_a_broken_entry(tmp_path):
    prog = maps.StoredProgram(lambda x: 2 * x, static=0, folder=tmp_path)
    prog(jnp.ones(2))
    for f in tmp_path.glob("*.jaxexport"):
        f.write_bytes(b"truncated")
    again = maps.StoredProgram(lambda x: 3 * x, static=0, folder=tmp_path)
    np.testing.assert_array_equal(again(jnp.ones(2)), [3.0, 3.0])  # traced afresh
    assert again.hits == 0


@pytest.fixture(scope="module")
def small():
    spec = je.presets.get("si-1cyl")
    ops = maps.latin_hypercube(
        9, key=jax.random.key(2), speed_rpm=(1500.0, 4000.0), intake_pressure_bar=(0.5, 0.9)
    )
    kw = dict(n_cycles=1, seed=3, step_deg=1.0, output_step_deg=2.0, warmup_cycles=1)
    return spec, ops, kw


def test_seven_and_nine_points_share_one_program(small, tmp_path):
    spec, ops, kw = small
    seven = maps.index(ops, slice(0, 7))
    r7, _ = maps.simulate_batch(spec, seven, program_dir=tmp_path, **kw)
    r9, _ = maps.simulate_batch(spec, ops, program_dir=tmp_path, **kw)
    assert len(list(tmp_path.glob("*.jaxexport"))) == 1, "7 and 9 points must share a program"
    (tree,) = tmp_path.glob("*.tree.json")  # the output tree as JSON, never a pickle
    assert '"class": "SimResult"' in json.dumps(json.loads(tree.read_text()))
    assert r7.pressure.shape[0] == 7 and r9.pressure.shape[0] == 9  # the padding is dropped
    # Unbucketed: a vmap exactly 7 wide, no padding, jitted in this process.
    ref, _ = maps.simulate_batch(spec, seven, lanes=7, **kw)
    for f in ("pressure", "imep_pa", "pmax_pa", "omega"):
        np.testing.assert_allclose(getattr(r7, f), getattr(ref, f), rtol=1e-9, err_msg=f)
        np.testing.assert_array_equal(getattr(r9, f)[:7], getattr(r7, f), err_msg=f)
    # Read back from disk (a new process's path): the same numbers as the traced program.
    maps._batch._PROGRAMS.clear()
    again, _ = maps.simulate_batch(spec, seven, program_dir=tmp_path, **kw)
    np.testing.assert_array_equal(again.pressure, r7.pressure)
