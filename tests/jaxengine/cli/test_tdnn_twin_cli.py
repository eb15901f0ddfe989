"""`jaxengine train tdnn --twin twin.toml`: regime (b) on a tiny twin, and its bad input."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import jaxengine as je
from estimators.tdnn.model_file import read_header
from jaxengine.cli import app


def _twin(folder, spec, *, speeds=True):
    """A twin TOML and the report beside it: two fitted fired records, one run-down, one held
    out (the operating points come from the two fitted fired ones)."""
    toml = folder / "twin.toml"
    toml.write_text(je.spec_to_toml(spec))
    law = lambda p, e: dict(
        intake_pressure_bar=p, start_deg=-20.0, duration_deg=45.0, m=2.0, energy_j=e
    )
    rows = [
        dict(name="a.txt", motored=False, held_out=False, own=law(0.8, 250.0)),
        dict(name="b.txt", motored=False, held_out=False, own=law(0.6, 180.0)),
        dict(name="run-down.txt", motored=True, held_out=False, own=law(0.9, 0.0)),
        dict(name="c.txt", motored=False, held_out=True, own=law(0.7, 220.0)),
    ]
    if speeds:
        for r in rows:
            r["speed_rpm"] = 3000.0
    (folder / "twin.json").write_text(json.dumps({"records": rows}))
    return toml


def _train(*args):
    return CliRunner().invoke(app, ["train", "tdnn", *map(str, args)])


TINY = ["--twin-records", 3, "--twin-cycles", 4, "--delays", 200, "--steps", 0]
TINY += ["--val-fraction", 0.3]


def test_regime_b_trains_on_the_twin_alone(tmp_path):
    twin = _twin(tmp_path, je.presets.get("genset-196"), speeds=False)
    out = tmp_path / "b.eqx"
    r = _train("--twin", twin, "--twin-speed-rpm", 3000, "--out", out, *TINY)
    assert r.exit_code == 0, r.output
    assert "validation R2: TDNN" in r.output and "B1" in r.output
    meta = read_header(out)[0]["meta"]
    assert meta["regime"] == "b" and meta["twin_records"] == 3 and meta["data"] == []
    assert np.isfinite(meta["val_r2"])
    # 4 cycles leave too short a validation part for K = 200 at --val-fraction 0.1
    short = [*TINY[:-2], "--val-fraction", 0.1]
    r = _train("--twin", twin, "--twin-speed-rpm", 3000, "--out", tmp_path / "s.eqx", *short)
    assert r.exit_code != 0 and "--twin-cycles 4" in r.output and "or more" in r.output


def test_twin_bad_input_is_one_clear_line(tmp_path):
    out = tmp_path / "m.eqx"
    r = _train("--twin", tmp_path / "nope.toml", "--out", out, *TINY)
    assert r.exit_code != 0 and "--twin" in r.output and "no such file" in r.output
    spec = je.presets.get("genset-196")
    twin = _twin(tmp_path, spec, speeds=False)
    r = _train("--twin", twin, "--out", out, *TINY)  # no speed anywhere
    assert r.exit_code != 0 and "--twin-speed-rpm" in r.output
    (tmp_path / "twin.json").unlink()
    r = _train("--twin", twin, "--out", out, *TINY)
    assert r.exit_code != 0 and "twin.json" in r.output and "jaxengine fit twin" in r.output
    (tmp_path / "bad.toml").write_text("[geometry]\nbore = 'wide'\n")
    r = _train("--twin", tmp_path / "bad.toml", "--out", out, *TINY)
    assert r.exit_code != 0 and "not an engine spec TOML" in r.output
    r = _train("--out", out)
    assert r.exit_code != 0 and "--data" in r.output and "--twin" in r.output
    assert not out.exists()


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    from jaxengine.recording import (
        engine_for_recording,
        import_recording,
        records_dataset,
        synthetic_recording,
    )

    folder = tmp_path_factory.mktemp("twin_rec")
    spec = engine_for_recording(
        cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5
    )
    path = folder / "a.txt"
    synthetic_recording(spec, path, duration_s=0.4, heat_j=250.0)
    data = folder / "rec.h5"
    je.io.save(data, records_dataset([import_recording(path, spec)], spec))
    return data


def test_a_twin_of_another_engine_is_refused(tmp_path, imported):
    twin = _twin(tmp_path, je.presets.get("si-1cyl"))  # bore 85 mm, the records' 67 mm
    r = _train("--twin", twin, "--data", imported, "--out", tmp_path / "c.eqx", *TINY)
    assert r.exit_code != 0, r.output
    assert "--twin" in r.output and "bore 85.0 mm" in r.output and "67.0 mm" in r.output


def test_regime_c_fine_tunes_on_the_records(tmp_path, imported):
    twin = _twin(tmp_path, je.presets.get("genset-196"), speeds=False)
    out = tmp_path / "c.eqx"
    # a.txt's speed: the imported record's own; b.txt (not among --data): --twin-speed-rpm
    args = ["--twin", twin, "--data", imported, "--twin-speed-rpm", 3000, "--out", out]
    r = _train(*args, *TINY)
    assert r.exit_code == 0, r.output
    meta = read_header(out)[0]["meta"]
    assert meta["regime"] == "c" and meta["data"] == [str(imported)]
    assert meta["kept"] in ("pretrained", "least_squares", "trained")
