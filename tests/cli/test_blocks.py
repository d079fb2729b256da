"""Option blocks (cli/blocks.py): a dataclass parameter becomes one flag per field, named by the
field, and the command gets the dataclass back."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import pytest
import typer
from typer.testing import CliRunner

from relattr_viz.cli.blocks import grouped

runner = CliRunner()


@dataclass(frozen=True)
class Sizes:
    max_gap_s: Annotated[float, typer.Option(help="A gap.")] = 1.0
    every: Annotated[int, typer.Option(help="Every k-th.")] = 1


@dataclass(frozen=True)
class NoDefault:
    needed: Annotated[int, typer.Option()]


def _app(seen: list[object]) -> typer.Typer:
    def run(
        name: Annotated[str, typer.Argument()],
        sizes: Sizes = Sizes(),
        force: Annotated[bool, typer.Option()] = False,
    ) -> None:
        seen.append((name, sizes, force))

    app = typer.Typer()
    app.command()(grouped(run))
    app.command("other")(lambda: None)  # two commands, so that ``run`` is a subcommand
    return app


def test_a_block_is_one_flag_per_field_and_comes_back_whole() -> None:
    seen: list[object] = []
    app = _app(seen)
    r = runner.invoke(app, ["run", "x", "--max-gap-s", "2.5", "--force"])
    assert r.exit_code == 0, r.output
    assert seen == [("x", Sizes(max_gap_s=2.5), True)]
    r = runner.invoke(app, ["run", "y"])
    assert r.exit_code == 0, r.output
    assert seen[-1] == ("y", Sizes(), False)  # the block's defaults
    help_text = runner.invoke(app, ["run", "--help"]).stdout
    assert help_text.index("--max-gap-s") < help_text.index("--every") < help_text.index("--force")


def test_a_name_given_twice_or_a_field_without_default_fails_when_declared() -> None:
    def twice(every: Annotated[int, typer.Option()] = 0, sizes: Sizes = Sizes()) -> None: ...

    def needs(block: NoDefault = NoDefault(1)) -> None: ...

    with pytest.raises(TypeError, match="declared twice: every"):
        grouped(twice)
    with pytest.raises(TypeError, match="'needed' needs a default"):
        grouped(needs)
