"""The CLI's promises: outputs checked before any work and never replaced without --overwrite,
mismatched models and bad input as one `error:` line, plain wording; all on tiny inputs."""

import json
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from jaxengine.cli import app
from jaxengine.cli.common import number, plural
from jaxengine.cli.observe import INVALID_REASONS, invalid_reasons
from jaxengine.cli.progress import rate_text


DATA = (
    Path(__file__).resolve().parents[2] / "data" / "v0_1" / "dataset_si1cyl.h5"
)  # si-1cyl, 1 point, 2 cycles
TDNN = Path(__file__).resolve().parents[2] / "data" / "v0_1" / "tdnn.eqx"


def _cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _one_line_error(r, match):
    assert r.exit_code == 1, r.output
    assert "Traceback" not in r.output, r.output
    last = r.output.strip().splitlines()[-1]
    assert last.startswith("error: ") and match in last, r.output


def test_simulate_checks_the_output_folder_before_any_work(tmp_path):
    r = _cli(
        "simulate", "--engine", "si-1cyl", "--speed", "1500", "--out", tmp_path / "no" / "x.h5"
    )
    _one_line_error(r, "does not exist")
    assert len(r.output.strip().splitlines()) == 1
    (tmp_path / "d.h5").mkdir()
    r = _cli("simulate", "--speed", "1500", "--out", tmp_path / "d.h5")
    _one_line_error(r, "is a folder")


# Each verb that writes, with an existing output: refused before any work, the file untouched.
WRITERS = {
    "fit crank": ["fit", "crank", "--data", DATA, "--out", "{out}"],
    "fit crank plot": ["fit", "crank", "--data", DATA, "--out", "{new}", "--plot", "{out}"],
    "fit wiebe": ["fit", "wiebe", "--data", DATA, "--out", "{out}"],
    "analyze csv": ["analyze", DATA, "--csv", "{out}"],
    "analyze plot": ["analyze", DATA, "--plot", "{out}"],
    "analyze json": ["analyze", DATA, "--json", "{out}"],
    "plot": ["plot", DATA, "--out", "{out}"],
    "observe": ["observe", "--data", DATA, "--out", "{out}"],
    "train tdnn": ["train", "tdnn", "--data", DATA, "--out", "{out}"],
    "predict tdnn": ["predict", "tdnn", "--model", TDNN, "--data", DATA, "--out", "{out}"],
    "train lolimot": ["train", "lolimot", "--data", DATA, "--out", "{out}"],
    "predict lolimot": ["predict", "lolimot", "--model", TDNN, "--data", DATA, "--out", "{out}"],
}


@pytest.mark.parametrize("verb", list(WRITERS))
def test_no_output_is_replaced_without_overwrite(tmp_path, verb):
    out = tmp_path / "precious.out"
    out.write_bytes(b"precious")
    args = [str(a).format(out=out, new=tmp_path / "new.toml") for a in WRITERS[verb]]
    r = _cli(*args)
    _one_line_error(r, "already exists; pass --overwrite")
    assert out.read_bytes() == b"precious"
    assert not (tmp_path / "new.toml").exists()


def test_analyze_overwrites_when_asked(tmp_path):
    csv = tmp_path / "features.csv"
    csv.write_text("old")
    r = _cli("analyze", DATA, "--csv", csv, "--overwrite")
    assert r.exit_code == 0, r.output
    assert csv.read_text().startswith("op,cycle,cylinder")


def test_predict_with_a_model_of_another_engine_is_one_line(tmp_path):
    import estimators as es
    import fit
    import jaxengine as je

    x = np.random.default_rng(0).normal(size=(40, len(es.INPUT_NAMES)))
    model, _ = fit.lolimot(x, x[:, 0], n_models=1, input_names=es.INPUT_NAMES)
    four = es.MFB50Sensor(
        model=model,
        spec=je.presets.get("dmb-i4"),
        sensor="wheel",
        variant="flexible",
        cutoff_order=5.0,
        cylinders=(0, 1, 2, 3),
    )
    path = tmp_path / "i4.eqx"
    es.save_mfb50(path, four, meta={})
    r = _cli("predict", "lolimot", "--model", path, "--data", DATA, "--out", tmp_path / "p.h5")
    _one_line_error(r, str(DATA))
    r = _cli(
        "predict",
        "tdnn",
        "--model",
        TDNN,
        "--data",
        DATA,
        "--out",
        tmp_path / "p.h5",
        "--cylinder",
        3,
    )
    _one_line_error(r, "1 cylinder")
    assert not (tmp_path / "p.h5").exists()


@pytest.mark.parametrize(
    "text, match",
    [
        ("[grid]\nspeed_rpm = []\n", "the map has no operating points"),
        ('engine = "dmb-i5"\n[grid]\nspeed_rpm = [1500]\n', "engine = 'dmb-i5' is not a preset"),
    ],
)
def test_map_mistakes_name_the_map(tmp_path, text, match):
    m = tmp_path / "design.toml"
    m.write_text(text)
    r = _cli("simulate", "--map", m, "--out", tmp_path / "x.h5")
    _one_line_error(r, match)
    assert "--map" in r.output and "no such file" not in r.output


def test_a_flag_beside_a_map_says_it_replaces_the_maps_values(tmp_path):
    m = tmp_path / "design.toml"
    m.write_text("[grid]\nspeed_rpm = [1000, 2000]\n")
    # --fields stops the run before anything compiles, after the points are built.
    r = _cli(
        "simulate", "--map", m, "--speed", "1500", "--fields", "presure", "--out", tmp_path / "x.h5"
    )
    assert "note: --speed 1500 sets speed_rpm of all 2 map points" in r.output, r.output
    _one_line_error(r, "--fields")


def _records(path, x, y, rate=10240.0):
    with h5py.File(path, "w") as f:
        f["speed"], f["pressure"] = x, y
        f.attrs["rate_hz"] = rate
    return path


def test_train_tdnn_names_its_flags_and_the_bad_sample(tmp_path):
    t = np.arange(400) / 10240.0
    x = np.stack([300 + np.sin(2 * np.pi * 40 * t + i) for i in range(2)])
    y = 3e6 + 1e6 * (x - 300)
    short = _records(tmp_path / "short.h5", x, y)
    r = _cli("train", "tdnn", "--data", short, "--out", tmp_path / "m.eqx", "--delays", 380)
    _one_line_error(r, "--delays")
    assert "n_delays" not in r.output
    x[1, 123] = np.nan
    bad = _records(tmp_path / "nan.h5", x, y)
    r = _cli("train", "tdnn", "--data", bad, "--out", tmp_path / "m.eqx", "--delays", 16)
    _one_line_error(r, f"{bad}: record 1: speed is nan at sample 123")
    assert not (tmp_path / "m.eqx").exists()


def test_every_nan_cycle_of_observe_is_flagged_and_explained():
    p = np.ones((1, 3, 2, 8))
    online = p.copy()
    p[0, 0, 0, :2] = np.nan  # record starts inside cycle 0: online NaN too
    online[0, 0, 0, :2] = np.nan
    p[0, 1, 1, 5] = np.nan  # the refinement failed where the on-line estimate is whole
    event_inside = np.ones((1, 3, 2), bool)
    event_inside[0, 2, 0] = False
    code = invalid_reasons(SimpleNamespace(valid=event_inside, pressure=p, pressure_online=online))
    nan_cycle = ~np.all(np.isfinite(p), axis=-1)
    assert np.all(code[nan_cycle] != 0) and np.all(code[~event_inside] == 1)
    assert code[0, 0, 0] == 2 and code[0, 1, 1] == 3 and np.sum(code != 0) == 3
    assert set(np.unique(code)) - {0} <= set(INVALID_REASONS)
    json.dumps(INVALID_REASONS)  # the file's attribute


def test_wording():
    assert plural(1, "operating point") == "1 operating point"
    assert plural(3, "operating point") == "3 operating points"
    assert number(0.0026000000070780516) == "0.0026" and number(1500.0) == "1500"
    assert number(12345) == "12345" and number("rk4") == "rk4"
    assert rate_text(250.0, "cycle") == "250 cycles/s"
    assert rate_text(0.25, "cycle") == "4.0 s/cycle"  # never "0 cycles/s"


VERBS = [
    ["simulate"],
    ["info"],
    ["plot"],
    ["analyze"],
    ["observe"],
    ["train", "tdnn"],
    ["predict", "tdnn"],
    ["train", "lolimot"],
    ["predict", "lolimot"],
    ["fit", "crank"],
    ["fit", "wiebe"],
    ["control"],
]


@pytest.mark.parametrize("verb", VERBS, ids=" ".join)
def test_help_shows_an_example_and_plain_flags(verb):
    r = _cli(*verb, "--help")
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.replace("`", "").split())
    assert "Example: jaxengine " + " ".join(verb) in text, r.output
    assert "<bool>" not in r.output
    assert "--overwrite" in r.output or verb == ["info"]


def test_library_progress_is_a_callable_and_draws_nothing_itself(capsys):
    import jax.numpy as jnp

    from fit import train

    seen = []
    loss = lambda w, b: jnp.sum((w - b["y"]) ** 2)
    train(
        jnp.zeros(2),
        loss,
        {"y": jnp.ones((4, 2))},
        steps=12,
        progress=lambda done, total: seen.append((done, total)),
    )
    assert seen[0] == (1, 12) and seen[-1] == (12, 12)
    train(jnp.zeros(2), loss, {"y": jnp.ones((4, 2))}, steps=3, progress=True)
    err = capsys.readouterr().err
    assert "training: 3/3" in err and err.endswith("\n")
