"""The `jaxengine` command line (typer): the composition root, registering every verb.

One module per verb group (simulate, info + plot, analyze, import, observe, tdnn, lolimot,
fit); they share `common` (one-line errors), `output` (output-file safety) and `progress` (the
bar). The verb modules import only typer at their top; numpy, jax, estimators/ and fit/ are imported
inside the verbs, so `jaxengine --help` does not load them.
"""

import os

import typer

from jaxengine.cli.common import HELP_STYLE


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="jaxengine: simulate engines, analyse pressure traces, fit and estimate.",
    **HELP_STYLE,
)
# Verb groups shared by several estimators: `jaxengine train tdnn`, `jaxengine predict lolimot`, ...
train_app = typer.Typer(
    no_args_is_help=True, help="Train a virtual sensor on a dataset.", **HELP_STYLE
)
predict_app = typer.Typer(
    no_args_is_help=True, help="Run a trained virtual sensor on a dataset.", **HELP_STYLE
)
app.add_typer(train_app, name="train")
app.add_typer(predict_app, name="predict")


@app.callback()
def _options(
    no_cache: bool = typer.Option(
        False,
        "--no-cache",
        help="Compile everything afresh: do not read or write the compilation cache "
        "(~/.cache/jaxengine/xla; JAXENGINE_CACHE_DIR moves it).",
    ),
) -> None:
    """jaxengine: simulate engines, analyse pressure traces, fit and estimate."""
    if no_cache:
        os.environ["JAXENGINE_NO_CACHE"] = "1"
    from jaxengine.cli.compile_cache import enable_compile_cache

    enable_compile_cache()


def _register() -> None:
    # estimators/ and fit/ are imported inside the verbs that need them, so the library's imports
    # keep pointing one way and the CLI starts fast.
    from jaxengine.cli.analyze import analyze
    from jaxengine.cli.info import info, plot
    from jaxengine.cli.simulate import simulate

    app.command("simulate")(simulate)
    app.command("info")(info)
    app.command("plot")(plot)
    app.command("analyze")(analyze)

    from jaxengine.cli.importing import import_files

    app.command("import")(import_files)

    from jaxengine.cli.tdnn import train_tdnn
    from jaxengine.cli.tdnn_predict import predict_tdnn

    train_app.command("tdnn")(train_tdnn)
    predict_app.command("tdnn")(predict_tdnn)

    from jaxengine.cli.observe import observe

    app.command("observe")(observe)

    from jaxengine.cli.control import control

    app.command("control")(control)

    from jaxengine.cli.lolimot import predict_lolimot
    from jaxengine.cli.lolimot_train import train_lolimot

    train_app.command("lolimot")(train_lolimot)
    predict_app.command("lolimot")(predict_lolimot)

    from jaxengine.cli.misfire import predict_misfire, train_misfire

    train_app.command("misfire")(train_misfire)
    predict_app.command("misfire")(predict_misfire)

    from jaxengine.cli.fit import fit_app

    app.add_typer(fit_app, name="fit")


_register()

if __name__ == "__main__":
    app()
