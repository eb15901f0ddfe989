"""The `jaxengine` command line (typer). Verbs live beside the code they drive and are registered here."""

import typer


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="jaxengine: simulate engines, analyse pressure traces, fit and estimate.",
)


def _register() -> None:
    # Verbs are registered lazily so `jaxengine --help` stays fast and imports point one way.
    pass


_register()

if __name__ == "__main__":
    app()
