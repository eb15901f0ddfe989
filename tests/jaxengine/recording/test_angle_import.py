"""Angle-domain files (pressure per crank-angle step, cycle after cycle): synthetic ones with a
known TDC written as text in every layout, the depcik and LibICE-post traces of
../shared/real-data (skipped when absent) against the hand analysis, and bad input."""

import json
import pathlib

import numpy as np
import pytest
from typer.testing import CliRunner

import jaxengine as je
from jaxengine.cli import app
from jaxengine.recording import RecordingError, engine_for_recording, read_recording
from jaxengine.recording.angle_axis import (
    is_angle_domain,
    looks_like_angle_axis,
    read_angle_recording,
)
from jaxengine.recording.angle_batch import import_angle_recordings
from jaxengine.recording.angle_import import AngleOptions, calibrate_angle_recording
from jaxengine.recording.dataset import records_dataset
from jaxengine.recording.synthetic_angle import write_angle_recording


SPEC = je.presets.get("si-1cyl")
ROOT = pathlib.Path(__file__).resolve().parents[3]
REAL = ROOT.parent / "shared" / "real-data"
DEPCIK = REAL / "depcik__heat-release"
LIBICE = REAL / "RamogninoF__LibICE-post"
HAND = ROOT / "benchmarks" / "results" / "analysis_real_data.json"
TDC_FILE = 2.0  # the file angle of firing TDC in the synthetic files


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """A motored and a fired file of one set-up (TDC at file angle 2 deg), imported together."""
    folder = tmp_path_factory.mktemp("angle")
    paths = [folder / "motored.txt", folder / "fired.txt"]
    write_angle_recording(SPEC, paths[0], heat_j=0.0, tdc_file_deg=TDC_FILE, step_deg=1.0)
    write_angle_recording(SPEC, paths[1], heat_j=300.0, tdc_file_deg=TDC_FILE, step_deg=1.0)
    done, errors = import_angle_recordings(paths, SPEC, AngleOptions(speed_rpm=2000.0))
    return paths, done, errors


def test_motored_tdc_found_and_given_to_the_fired(pair, tmp_path):
    paths, done, errors = pair
    assert not errors, errors
    motored, fired = done
    assert motored.info["motored"] and not fired.info["motored"]
    assert motored.info["tdc_method"] == "thermodynamic"
    # the synthetic cycle has no heat loss: the thermodynamic TDC is the true one
    assert abs(float(motored.calibration.tdc_angle_deg) - TDC_FILE) < 0.3
    assert fired.info["tdc_from"] == "motored records"
    assert float(fired.calibration.tdc_angle_deg) == float(motored.calibration.tdc_angle_deg)
    assert motored.result.pressure.shape == (3, 1, 720)
    grid = np.asarray(motored.result.crank_angle_deg)
    assert grid[0] == -360.0 and grid[-1] == 359.0
    # the written pressure back, TDC at 0: the motored peak within a degree of TDC
    assert abs(float(np.mean(motored.result.pmax_deg))) < 1.0
    ds = records_dataset(done, SPEC)
    je.io.save(tmp_path / "rec.h5", ds)
    back = je.io.load(tmp_path / "rec.h5")
    assert isinstance(back.result, je.io.MeasuredResult)
    assert back.result.pressure.shape == (2, 3, 1, 720)
    np.testing.assert_allclose(back.meta["calibration"]["tdc_angle_deg"], [2.0, 2.0], atol=0.3)
    imep = np.nanmean(back.result.imep_pa[:, :, 0], axis=1)
    assert imep[1] > 2e5 and abs(imep[0]) < 0.3e5
    assert np.allclose(back.result.mean_speed_rpm[0], 2000.0)


@pytest.mark.parametrize("layout", ["wide", "continuous"])
def test_layouts_read_into_the_same_cycles(tmp_path, layout):
    long, other = tmp_path / "long.txt", tmp_path / f"{layout}.txt"
    a = write_angle_recording(SPEC, long, step_deg=1.0, start_deg=0.0, n_cycles=4)
    write_angle_recording(SPEC, other, step_deg=1.0, start_deg=0.0, n_cycles=4, layout=layout)
    ref = read_angle_recording(long, columns="angle,pressure")
    columns = "angle,pressure*" if layout == "wide" else "angle,pressure"
    rec = read_angle_recording(other, columns=columns)
    assert rec.values.shape == ref.values.shape == (4, 720)
    np.testing.assert_allclose(rec.values, ref.values)
    np.testing.assert_allclose(rec.angle_deg, a["angle_deg"])
    assert rec.full and rec.unit == "bar"


def test_partial_window_with_its_window(tmp_path):
    path = tmp_path / "ivc_evo.txt"
    write_angle_recording(
        SPEC, path, window_deg=(-140.0, 120.0), n_cycles=1, step_deg=1.0, tdc_file_deg=0.0
    )
    rec = read_angle_recording(path, speed_rpm=1500.0)
    assert not rec.full and rec.n_cycles == 1 and rec.guessed
    imp = calibrate_angle_recording(rec, SPEC, AngleOptions(angle_zero_deg=0.0))
    grid = np.asarray(imp.result.crank_angle_deg)
    assert (grid[0], grid[-1]) == (-140.0, 120.0)
    assert imp.info["partial"] and imp.info["tdc_method"] == "given"
    assert float(imp.result.imep_pa[0, 0]) > 1e5


def test_relative_pressure_pegged(tmp_path):
    path = tmp_path / "relative.txt"
    write_angle_recording(SPEC, path, heat_j=0.0, offset_bar=-0.6, step_deg=1.0)
    rec = read_angle_recording(path, columns="angle,pressure")
    imp = calibrate_angle_recording(rec, SPEC, AngleOptions(angle_zero_deg=0.0, absolute=False))
    assert imp.info["pegged"]
    # the offset written back: p = gain * (value - offset), the value in bar
    np.testing.assert_allclose(np.asarray(imp.calibration.pressure_offset_v), -0.6, atol=0.1)


def test_unit_and_gain_from_the_channel_map(tmp_path):
    path, toml = tmp_path / "volts.txt", tmp_path / "map.toml"
    write_angle_recording(SPEC, path, step_deg=1.0, unit="Pa")
    toml.write_text(
        "[recording]\nspeed_rpm = 1800.0\nangle_zero_deg = 0.0\n"
        '[channels.angle]\ncolumn = 0\nrole = "angle"\n'
        '[channels.p]\ncolumn = 1\nrole = "pressure"\nunit = "bar"\ngain = 1e-5\n'
    )
    rec = read_angle_recording(path, channel_map=str(toml))
    assert rec.unit == "bar" and rec.speed_rpm == 1800.0 and rec.angle_zero_deg == 0.0
    assert 5.0 < float(rec.values.max()) < 100.0
    assert is_angle_domain(path, channel_map=str(toml))


def test_angle_axis_recognised_and_time_not():
    assert looks_like_angle_axis(np.tile(np.arange(-180.0, 540.0, 0.2), 2))
    assert looks_like_angle_axis(np.arange(-143.0, 124.0, 1.0))
    assert not looks_like_angle_axis(np.arange(20_000) / 1e4)
    assert not looks_like_angle_axis(np.arange(0.0, 360.0, 1.0), "time [s]")
    assert not looks_like_angle_axis(np.random.default_rng(0).normal(size=500))


def _write(path, angle, p):
    np.savetxt(path, np.c_[angle, p], delimiter="\t")
    return str(path)


@pytest.mark.parametrize(
    ("case", "words", "line"),
    [
        ("backwards", "does not increase within a cycle", 102),
        ("step", "the angle step varies", 201),
        ("short", "fewer than one cycle", 1),
    ],
)
def test_bad_angle_one_clear_error(tmp_path, case, words, line):
    a = np.tile(np.arange(-360.0, 360.0, 1.0), 2)
    if case == "backwards":
        a[101] = a[100] - 0.5
    elif case == "step":
        a[200:720] += 0.5
    else:
        a = np.arange(0.0, 120.0, 1.0)
    path = _write(tmp_path / f"{case}.txt", a, 1.0 + np.abs(np.sin(np.deg2rad(a))))
    with pytest.raises(RecordingError) as e:
        read_angle_recording(path, columns="angle,pressure")
    msg = str(e.value)
    assert msg.startswith(path) and words in msg and f"line {line}" in msg, msg
    assert "\n" not in msg


def test_time_domain_reader_refuses_an_angle_map(tmp_path):
    path = _write(tmp_path / "a.txt", np.arange(720.0), np.ones(720))
    with pytest.raises(RecordingError, match="angle-domain"):
        read_recording(path, columns="angle,pressure")


def test_cli_imports_an_angle_file(tmp_path):
    path, out = tmp_path / "run.txt", tmp_path / "rec.h5"
    write_angle_recording(SPEC, path, step_deg=1.0, tdc_file_deg=0.0)
    res = CliRunner().invoke(
        app,
        ["import", str(path), "--out", str(out), "--engine", "si-1cyl",
         "--angle-zero-deg", "0", "--speed-rpm", "1500"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "3/3 cycles" in res.output and "1500 rpm (given)" in res.output
    assert "column 0 taken as the crank angle" in res.output
    back = je.io.load(out)
    assert back.result.pressure.shape == (1, 3, 1, 720)


# -- the real traces (read in place; skipped when absent) -----------------------------------

need_real = pytest.mark.skipif(
    not (DEPCIK.is_dir() and LIBICE.is_dir() and HAND.is_file()),
    reason=f"real angle-domain traces not found at {REAL}",
)


@need_real
@pytest.mark.slow
def test_depcik_motored_tdc_and_fired_imep_as_by_hand():
    hand = json.loads(HAND.read_text())["depcik"]
    spec = engine_for_recording(
        cylinders=1, bore_mm=86, stroke_mm=75, conrod_mm=118, compression_ratio=21.2
    )
    files = [DEPCIK / "YanmarL100vMotoringv2014.txt", DEPCIK / "18.0NM_DME_ULSD_18ESRRaw.txt"]
    (mot, fired), errors = import_angle_recordings(files, spec, AngleOptions(speed_rpm=1799.9))
    assert not errors
    assert mot.info["motored"] and not fired.info["motored"]
    # the file's zero is TDC + offset: TDC at file angle -offset
    offset = -float(mot.calibration.tdc_angle_deg)
    assert abs(offset - hand["motored"]["summary"]["tdc_offset_deg"]) < 0.5
    assert fired.info["tdc_from"] == "motored records"
    imep = float(np.mean(fired.result.imep_pa)) / 1e5
    ref = hand["fired_corrected_by_motored_tdc_nominal_cr"]["summary"]["imep_bar"]
    assert abs(imep - ref) < 0.3


@need_real
def test_libice_windows_as_by_hand():
    hand = json.loads(HAND.read_text())["ramognino"]
    spec = engine_for_recording(
        cylinders=1, bore_mm=128, stroke_mm=144, conrod_mm=241.5, compression_ratio=20.3
    )
    for key in ("A25", "A100"):
        (rec,), errors = import_angle_recordings(
            [LIBICE / f"pExp{key}"], spec, AngleOptions(angle_zero_deg=0.0)
        )
        assert not errors and rec.info["partial"] and not rec.info["pegged"]
        assert rec.info["window_deg"] == hand[key]["window_deg"]
        assert abs(float(rec.result.pmax_pa[0, 0]) / 1e5 - hand[key]["summary"]["pmax_bar"]) < 1.0
        imep = float(rec.result.imep_pa[0, 0]) / 1e5
        assert abs(imep - hand[key]["summary"]["imep_bar"]) < 0.05
