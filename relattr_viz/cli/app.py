"""The ``relattr-viz`` Typer application: its name, ``--version`` and ``-h``/``--help``, and
:func:`command`, which registers a command on it (options in blocks, old flag spellings refused)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, TypeVar

import typer

from relattr_viz.cli.blocks import grouped
from relattr_viz.cli.renamed import RenamedFlagsCommand

__all__ = ["app", "command"]

F = TypeVar("F", bound=Callable[..., None])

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


def command(name: str | None = None) -> Callable[[F], F]:
    """Register a command function on :data:`app` (named ``name``, default: the function's name
    with dashes): its option blocks spread into flags (:func:`~relattr_viz.cli.blocks.grouped`),
    an old spelling of a renamed flag refused in one line (:mod:`.renamed`). The function itself
    is returned as it was."""

    def register(func: F) -> F:
        app.command(name, cls=RenamedFlagsCommand)(grouped(func))
        return func

    return register
