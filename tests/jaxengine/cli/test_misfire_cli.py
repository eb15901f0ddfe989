"""`train misfire` / `predict misfire`: the threshold learnt from training records finds the
misfired cycles of other records, every cycle without a verdict says why, a model of another
wheel is refused, and on the real genset records the motored test record is flagged whole."""

from pathlib import Path

import h5py
import numpy as np
import pytest
from misfire_runs import save_runs
from typer.testing import CliRunner

from jaxengine.cli import app


REAL = Path(__file__).resolve().parents[3].parent / "shared" / "real-data" / "tue-4gb10"


def _cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _error(r, *match):
    assert r.exit_code == 1, r.output
    last = r.output.strip().splitlines()[-1]
    assert last.startswith("error: ") and all(m in last for m in match), r.output


def _pattern(n, *misfired):
    p = np.zeros(n, bool)
    p[list(misfired)] = True
    return p


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("misfire")
    fired = save_runs(d / "fired.h5", [_pattern(10), _pattern(10)], seed=1)
    motored = save_runs(d / "motored.h5", [np.ones(10, bool)], motored=True, seed=5)
    model = d / "misfire.toml"
    r = _cli("train", "misfire", "--data", fired, "--data", motored, "--out", model)
    assert r.exit_code == 0, r.output
    assert "20 fired cycles" in r.output and "10 motored cycles" in r.output
    return d, model


def test_predict_flags_the_misfired_cycles_of_other_records(trained, tmp_path):
    d, model = trained
    patterns = [_pattern(12, 3, 4, 9), _pattern(12)]
    test = save_runs(tmp_path / "test.h5", patterns, seed=8, invalid=[(1, 6)])
    out = tmp_path / "pred.h5"
    r = _cli("predict", "misfire", "--model", model, "--data", test, "--out", out)
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        got = {k: f[k][...] for k in f}
        assert f.attrs["format"] == "jaxengine-prediction"
    valid = got["cycle_valid"].astype(bool)
    truth = np.concatenate(patterns)
    np.testing.assert_array_equal(got["misfire_pred"][valid].astype(bool), truth[valid])
    # the invalid cycle: no verdict, no score, and the reason
    assert valid.sum() == 23 and got["invalid_reason"][12 + 6] == 1
    assert np.isnan(got["score"][12 + 6]) and got["misfire_pred"][12 + 6] == 0
    assert np.all(np.isfinite(got["score"][valid]))
    np.testing.assert_array_equal(got["record"], np.repeat([0, 1], 12))


def test_a_model_of_another_wheel_is_refused_with_one_line(trained, tmp_path):
    _, model = trained
    other = save_runs(tmp_path / "36-1.h5", [_pattern(10)], wheel=(36, 1))
    r = _cli("predict", "misfire", "--model", model, "--data", other, "--out", tmp_path / "p.h5")
    _error(r, str(model), "trained for wheel 60-2", "has wheel 36-1")
    not_a_model = tmp_path / "x.toml"
    not_a_model.write_text('format = "jaxengine-tdnn"\n')
    r = _cli(
        "predict", "misfire", "--model", not_a_model, "--data", other, "--out", tmp_path / "q.h5"
    )
    _error(r, str(not_a_model), "train misfire")


@pytest.mark.skipif(not REAL.is_dir(), reason=f"the genset recordings are not at {REAL}")
def test_real_records_the_motored_test_record_is_flagged_and_the_fired_one_not(tmp_path):
    import jaxengine as je
    from jaxengine.recording import engine_for_recording, import_recordings, records_dataset

    spec = engine_for_recording(
        cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5
    )
    sets = {
        "train": ["E5/E5_Full_load_1", "E5/E5_N0_load_1", "E15/E15_half_load_3"],
        "test": ["E5/E5_Half_load_2", "E15/E15_half_load_5"],
    }
    paths = {}
    for name, files in sets.items():
        done, errors = import_recordings([REAL / f"{f}.txt.gz" for f in files], spec)
        assert not errors and len(done) == len(files)
        paths[name] = tmp_path / f"{name}.h5"
        je.io.save(paths[name], records_dataset(done, spec))
    model, out = tmp_path / "m.toml", tmp_path / "pred.h5"
    assert _cli("train", "misfire", "--data", paths["train"], "--out", model).exit_code == 0
    r = _cli("predict", "misfire", "--model", model, "--data", paths["test"], "--out", out)
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        pred, motored = f["misfire_pred"][...].astype(bool), f["motored_true"][...].astype(bool)
        valid = f["cycle_valid"][...].astype(bool)
    assert motored[valid].sum() >= 4 and (~motored[valid]).sum() >= 10
    np.testing.assert_array_equal(pred[valid], motored[valid])


@pytest.mark.parametrize("verb", [["train", "misfire"], ["predict", "misfire"]], ids=" ".join)
def test_help_shows_an_example_and_plain_flags(verb):
    r = _cli(*verb, "--help")
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.replace("`", "").split())
    assert "Example: jaxengine " + " ".join(verb) in text, r.output
    assert "<bool>" not in r.output and "--overwrite" in r.output


def test_no_output_is_replaced_and_uncalibrated_records_are_refused(trained, tmp_path):
    from misfire_runs import runs_dataset

    import jaxengine as je

    d, model = trained
    precious = tmp_path / "precious.h5"
    precious.write_text("keep")
    fired = d / "fired.h5"
    r = _cli("predict", "misfire", "--model", model, "--data", fired, "--out", precious)
    _error(r, str(precious), "--overwrite")
    r = _cli("train", "misfire", "--data", fired, "--out", precious)
    _error(r, str(precious), "--overwrite")
    assert precious.read_text() == "keep"
    ds = runs_dataset([_pattern(10, 2)], seed=4)
    cal = ds.sensors["calibration"]
    fields = {k: getattr(cal, k) for k in cal.__dataclass_fields__}
    fields["tdc_angle_deg"] = np.full(1, np.nan)  # one record
    ds = je.io.Dataset(
        ops=ds.ops,
        result=ds.result,
        sensors={"calibration": je.io.PressureCalibration(**fields)},
        spec=ds.spec,
        meta=ds.meta,
    )
    bad = tmp_path / "no_tdc.h5"
    je.io.save(bad, ds)
    out = tmp_path / "p.h5"
    r = _cli("predict", "misfire", "--model", model, "--data", bad, "--out", out)
    _error(r, str(bad), "TDC not calibrated", "--uncalibrated")
    r = _cli("predict", "misfire", "--model", model, "--data", bad, "--out", out, "--uncalibrated")
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        assert f["misfire_pred"][...].tolist() == _pattern(10, 2).astype(int).tolist()
    r = _cli("train", "misfire", "--data", bad, "--out", tmp_path / "m.toml")
    _error(r, str(bad), "TDC not calibrated")


def test_a_threshold_from_fired_records_alone_still_finds_the_misfires(trained, tmp_path):
    d, _ = trained
    model = tmp_path / "fired_only.toml"
    r = _cli("train", "misfire", "--data", d / "fired.h5", "--out", model)
    assert r.exit_code == 0 and "0 motored cycles" in r.output, r.output
    pattern = _pattern(12, 2, 7)
    test = save_runs(tmp_path / "t.h5", [pattern], seed=9)
    out = tmp_path / "p.h5"
    assert _cli("predict", "misfire", "--model", model, "--data", test, "--out", out).exit_code == 0
    with h5py.File(out) as f:
        np.testing.assert_array_equal(f["misfire_pred"][...].astype(bool), pattern)
