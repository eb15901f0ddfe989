"""`jaxengine control`: its mistakes are one line naming the flag or file, before any work."""

import pytest
from typer.testing import CliRunner

from jaxengine.cli import app
from jaxengine.cli.control import ramp, schedule_file


def _cli(*args):
    return CliRunner().invoke(app, ["control", *[str(a) for a in args]])


def test_ramps_and_constants():
    assert list(ramp("--speed", "2000", 3)) == [2000.0, 2000.0, 2000.0]
    assert list(ramp("--intake-pressure", "0.4:0.8", 3)) == pytest.approx([0.4, 0.6, 0.8])


@pytest.mark.parametrize(
    "args, match",
    [
        (["--intake-pressure", "0.4-0.9"], "--intake-pressure '0.4-0.9': give a number or a ramp"),
        (["--speed", "1:2:3"], "--speed '1:2:3': at most one ':'"),
        (["--sensor", "lidar"], "--sensor 'lidar': use ideal, pressure or"),
        (["--sensor", "missing.eqx"], "--sensor missing.eqx: no such file"),
        (["--schedule", "missing.toml"], "--schedule missing.toml: no such file"),
        (["--spark-map", "missing.toml"], "--spark-map missing.toml: no such file"),
        (["--engine", "changfa-186f"], "--engine changfa-186f: a compression-ignition engine"),
    ],
)
def test_bad_flags_are_one_line(tmp_path, monkeypatch, args, match):
    monkeypatch.chdir(tmp_path)
    r = _cli("--out", "loop.h5", *args)
    assert r.exit_code == 1, r.output
    assert r.output.strip().splitlines()[-1].startswith("error: " + match), r.output
    assert not (tmp_path / "loop.h5").exists()


def test_a_schedule_file_is_segments_of_holds_and_ramps(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text(
        "[[segment]]\ncycles = 3\nspeed_rpm = 2000\n"
        "[[segment]]\ncycles = 3\nintake_pressure_bar = [0.5, 0.9]\nburn_rate_factor = 1.2\n"
    )
    prof = schedule_file(f)
    assert list(prof["speed_rpm"]) == [2000.0] * 6  # held into the next segment
    assert list(prof["intake_pressure_bar"][:3]) == [0.6] * 3  # the default until given
    assert prof["intake_pressure_bar"][3:].tolist() == pytest.approx([0.5, 0.7, 0.9])
    assert list(prof["burn_rate_factor"]) == [1.0] * 3 + [1.2] * 3
    f.write_text("[[segment]]\ncycles = 3\nsped_rpm = 2000\n")
    with pytest.raises(Exception, match="unknown keys \\['sped_rpm'\\]"):
        schedule_file(f)
