"""Zarr v3 datasets: the HDF5 layout and names, named dimensions for xarray, done flags and resume,
foreign folders refused; `jaxengine simulate --out run.zarr` bit-identical to `--out run.h5`."""

import json
import pathlib

import h5py
import jax
import numpy as np
import pytest

import jaxengine.io as jio


pytest.importorskip("zarr")
xr = pytest.importorskip("xarray")
DATA = pathlib.Path(__file__).resolve().parents[1] / "data" / "v0_1" / "dataset_si1cyl.h5"


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def _three(ds):
    """The one-point dataset as three points (the second and third scaled, so they differ)."""
    scale = lambda x: np.concatenate([x, x * 2, x * 3]) if x.dtype.kind == "f" else x.repeat(3, 0)
    pick = lambda x: scale(np.asarray(x)) if np.ndim(x) else x
    return jax.tree.map(pick, (ds.ops, ds.result, ds.sensors))


def test_round_trip_keeps_every_array_and_names_the_dimensions(tmp_path):
    ds = jio.load(DATA)
    jio.save(tmp_path / "run.zarr", ds)
    back = jio.load(tmp_path / "run.zarr")
    assert back.meta["complete"] and back.meta["engine"] == ds.meta["engine"]
    assert back.meta["spec_toml"] == ds.meta["spec_toml"]
    for a, b in zip(_leaves((ds.result, ds.sensors)), _leaves((back.result, back.sensors))):
        np.testing.assert_array_equal(a, b)
    # The HDF5 names: result/<field>, sensors/wheel/<field>, ops/<field>, done.
    with h5py.File(DATA) as f:
        names = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
    stored = {
        p.parent.relative_to(tmp_path / "run.zarr").as_posix()
        for p in (tmp_path / "run.zarr").rglob("zarr.json")
    }
    assert {n for n in names if n != "spec"} <= stored
    res = xr.open_zarr(tmp_path / "run.zarr", group="result")
    assert res["pressure"].dims == ("op", "cycle", "cylinder", "sample")
    assert res["misfire"].dims == ("op", "cycle", "cylinder")  # unannotated: by its shape
    np.testing.assert_array_equal(res["pressure"].values, ds.result.pressure)
    assert xr.open_zarr(tmp_path / "run.zarr", group="sensors/wheel")["tooth_time"].dims[0] == "op"
    assert not jio.is_zarr_dataset(str(DATA)) and jio.is_zarr_dataset(str(tmp_path / "run.zarr"))


def test_writer_keeps_finished_batches_and_resumes(tmp_path):
    ds = jio.load(DATA)
    ops, res, sens = _three(ds)
    path = str(tmp_path / "run.zarr")
    header = {"seed": 3, "n_cycles": 2, "engine": "si-1cyl"}
    w = jio.DatasetWriter(path, spec=ds.spec, ops=ops, header=header)
    w.write(np.array([2]), *jax.tree.map(lambda x: x[2:] if np.ndim(x) else x, (res, sens)))
    part = jio.load(path)  # an interrupted run: the written point only, flagged incomplete
    assert not part.meta["complete"] and list(part.meta["op_index"]) == [2]
    np.testing.assert_array_equal(part.result.pressure[0], res.pressure[2])
    with pytest.raises(jio.DatasetError, match="operating point 0 is not in the store"):
        jio.load(path, ops=[0])
    with pytest.raises(jio.DatasetError, match="already exists; pass --overwrite"):
        jio.DatasetWriter(path, spec=ds.spec, ops=ops, header=header)
    with pytest.raises(jio.DatasetError, match="cannot resume, it was made with seed=3"):
        jio.DatasetWriter(path, spec=ds.spec, ops=ops, header={**header, "seed": 4}, resume=True)
    again = jio.DatasetWriter(path, spec=ds.spec, ops=ops, header=header, resume=True)
    assert list(again.pending()) == [0, 1]
    again.write(np.arange(2), *jax.tree.map(lambda x: x[:2] if np.ndim(x) else x, (res, sens)))
    whole = jio.load(path)
    assert whole.meta["complete"]
    for a, b in zip(_leaves((res, sens)), _leaves((whole.result, whole.sensors))):
        np.testing.assert_array_equal(a, b)
    meta = json.loads((tmp_path / "run.zarr" / "result" / "pressure" / "zarr.json").read_text())
    assert meta["chunk_grid"]["configuration"]["chunk_shape"][0] == 1  # the first batch's size


def test_a_foreign_folder_is_neither_read_resumed_nor_replaced(tmp_path):
    ds = jio.load(DATA)
    foreign = tmp_path / "photos.zarr"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("precious")
    for kw in ({"resume": True}, {"overwrite": True}):
        with pytest.raises(jio.DatasetError, match="not a jaxengine Zarr store"):
            jio.DatasetWriter(str(foreign), spec=ds.spec, ops=ds.ops, header={}, **kw)
    with pytest.raises(jio.DatasetError, match="not a jaxengine Zarr store"):
        jio.remove_dataset(str(foreign))
    with pytest.raises(jio.DatasetError, match="not a dataset file nor a Zarr store"):
        jio.load(foreign)
    (foreign / "zarr.json").write_text('{"zarr_format": 3, "node_type": "group", "attributes": {}}')
    with pytest.raises(jio.DatasetError, match="not a jaxengine Zarr store"):
        jio.load(foreign)
    assert (foreign / "keep.txt").read_text() == "precious"


SMALL = [
    "simulate",
    "--engine",
    "si-1cyl",
    "--speed",
    "1500,2500",
    "--cycles",
    "2",
    "--step",
    "1",
    "--output-step",
    "4",
    "--warmup-cycles",
    "1",
    "--batch-size",
    "1",
    "--seed",
    "11",
    "--no-plot",
]


def _cli(*args):
    from typer.testing import CliRunner

    from jaxengine.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def test_simulate_into_zarr_is_bit_identical_to_hdf5(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXENGINE_NO_CACHE", "1")  # in-process: leave the user's cache alone
    r = _cli(*SMALL, "--out", tmp_path / "a.h5")
    assert r.exit_code == 0, r.output
    r = _cli(*SMALL, "--out", tmp_path / "b.zarr")
    assert r.exit_code == 0, r.output
    # the summary table of the store (rich wraps its title at the terminal's width)
    text = " ".join(r.output.split())
    assert "b.zarr: means over cycles" in text, r.output
    import zarr

    z = zarr.open_group(tmp_path / "b.zarr", mode="r")
    with h5py.File(tmp_path / "a.h5") as f:
        names = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        for n in names:
            if n != "spec":
                np.testing.assert_array_equal(np.asarray(z[n][...]), f[n][()], err_msg=n)
    assert "result/pressure" in names and "sensors/wheel/tooth_time" in names
    # An existing store: refused, resumed (nothing left to do) or replaced, as an HDF5 file is.
    r = _cli(*SMALL, "--out", tmp_path / "b.zarr")
    assert r.exit_code != 0 and "already exists; pass --overwrite" in r.output
    r = _cli(*SMALL, "--out", tmp_path / "b.zarr", "--resume")
    assert r.exit_code == 0 and "resuming" in r.output, r.output


def test_simulate_refuses_a_foreign_zarr_folder(tmp_path):
    foreign = tmp_path / "photos.zarr"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("precious")
    for extra in ((), ("--overwrite",), ("--resume",)):
        r = _cli(*SMALL, "--out", foreign, *extra)
        assert r.exit_code != 0 and "not a jaxengine Zarr store" in r.output, r.output
    assert (foreign / "keep.txt").read_text() == "precious"
