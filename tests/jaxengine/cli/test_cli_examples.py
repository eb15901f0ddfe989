"""Every verb's documented example (the `Example:` of its --help) runs, on a tiny input.

Each example runs as written, with flags appended that only make it small (typer takes the last
of a repeated option). `train lolimot` / `predict lolimot` need a 4-cylinder map of many cycles:
their examples run in tests/estimators/test_lolimot.py::test_cli_train_and_predict_lolimot.
"""

import re
import shlex
import shutil

import pytest
from typer.testing import CliRunner

from jaxengine.cli import app


# In order: each writes what a later one reads (run.h5, crank.toml, tdnn.eqx).
EXAMPLES = [
    (["simulate"], ["--cycles", "2", "--warmup-cycles", "1", "--output-step", "4", "--no-plot"]),
    (["info"], []),
    (["plot"], []),
    (["analyze"], []),
    (["fit", "wiebe"], ["--iterations", "2"]),
    (["fit", "crank"], ["--max-steps", "2"]),
    (["observe"], ["--online"]),
    (["train", "tdnn"], ["--delays", "32", "--steps", "2", "--cycle-alpha", "1"]),
    (["predict", "tdnn"], []),
    (["control"], ["--engine", "si-1cyl", "--cycles", "4", "--plot", "loop.png"]),
]


def documented_example(verb: list[str]) -> list[str]:
    """The arguments of the `Example: \\`jaxengine ...\\`` in the verb's --help."""
    text = " ".join(CliRunner().invoke(app, [*verb, "--help"]).output.split())
    found = re.search(r"Example: `jaxengine ([^`]+)`", text)
    assert found, f"jaxengine {' '.join(verb)} --help shows no example"
    args = shlex.split(found.group(1))
    assert args[: len(verb)] == verb, args
    return args


@pytest.mark.slow
def test_every_documented_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for verb, small in EXAMPLES:
        if verb == ["train", "tdnn"]:
            shutil.copy("run.h5", "train.h5")
        if verb == ["predict", "tdnn"]:
            shutil.copy("run.h5", "test.h5")
        args = documented_example(verb) + small
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 0, f"jaxengine {' '.join(args)}:\n{r.output}"
    for name in (
        "run.h5",
        "op0.png",
        "features.csv",
        "analysis.png",
        "wiebe.h5",
        "crank.toml",
        "obs.h5",
        "tdnn.eqx",
        "pred.h5",
        "loop.h5",
        "loop.png",
    ):
        assert (tmp_path / name).exists(), name
