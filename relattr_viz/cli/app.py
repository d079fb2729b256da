"""The ``relattr-viz`` Typer application: its name, ``--version`` and ``-h``/``--help``."""

from __future__ import annotations

from typing import Annotated

import typer

__all__ = ["app"]

#: ``-h`` is ``--help`` on every command (subcommands inherit their parent's context settings)
CONTEXT = {"help_option_names": ["-h", "--help"]}

app = typer.Typer(
    name="relattr-viz",
    help="NCLT to MCAP, relative-attribute place recognition (BRS/RRS), and Rerun recordings.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings=CONTEXT,
    # plain help (click's): every flag name whole, help text rewrapped to the terminal's width
    rich_markup_mode=None,
)


def _print_version(value: bool) -> None:
    if value:
        from relattr_viz import __version__

        typer.echo(f"relattr-viz {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", help="Print the version and exit.", is_eager=True, callback=_print_version),
    ] = False,
) -> None:
    """NCLT to MCAP, relative-attribute place recognition (BRS/RRS), and Rerun recordings."""
