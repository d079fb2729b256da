"""Old spellings of renamed flags and the removed hidden aliases (issue 20): one line naming the
new flag, exit 2, nothing read or written."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from relattr_viz.cli import app
from relattr_viz.cli.renamed import RENAMED, renamed_flag
from tests.helpers.cli import command_options

runner = CliRunner()


@pytest.mark.parametrize(
    ("args", "old", "new"),
    [
        (["convert", "ROOT", "-s", "2012-08-04", "--gray"], "--gray", "--grayscale"),
        (["convert", "ROOT", "--max-gap=2", "-o", "OUT/x.mcap"], "--max-gap", "--max-gap-s"),
        (["convert", "ROOT", "--undistort", "OUT/u2d.txt"], "--undistort", "--undistort-map"),
        (["convert-many", "ROOT", "-o", "OUT", "--gray"], "--gray", "--grayscale"),
        (["convert-many", "ROOT", "-o", "OUT", "--max-gap", "2"], "--max-gap", "--max-gap-s"),
        (["convert-many", "ROOT", "-o", "OUT", "--undistort", "m"], "--undistort", "--undistort-map"),
        (["localize", "ROOT/a.mcap", "ROOT/b.mcap", "--results", "OUT/r.json"], "--results", "--out"),
        (["localize-many", "ROOT", "--results", "OUT/m.json"], "--results", "--out"),
        (["demo", "-o", "OUT", "--recording", "OUT/d.rrd", "--frames", "5"], "--recording", "--rrd"),
    ],
)
def test_an_old_spelling_is_one_line_naming_the_new_flag(
    tmp_path: Path, args: list[str], old: str, new: str
) -> None:
    root, out = tmp_path / "in", tmp_path / "out"
    root.mkdir()
    (root / "keep.txt").write_text("keep me")
    args = [a.replace("ROOT", str(root)).replace("OUT", str(out)) for a in args]
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    assert r.stderr == f"error: {old} was renamed {new}\n"
    assert r.stdout == ""
    assert not out.exists()  # nothing written
    assert [p.name for p in root.iterdir()] == ["keep.txt"]


def test_the_old_spellings_are_gone_and_the_new_ones_there() -> None:
    for command, renamed in RENAMED.items():
        opts = command_options(command)
        for old, new in renamed.items():
            assert old not in opts, (command, old)
            assert new in opts and not getattr(opts[new], "hidden", False), (command, new)


def test_only_a_flag_is_taken_for_an_old_spelling() -> None:
    assert renamed_flag("convert", ["--gray=1"]) == ("--gray", "--grayscale")
    assert renamed_flag("convert", ["--", "--gray"]) is None  # after --, an argument
    assert renamed_flag("convert", ["--grayscale", "--grid-cells", "3x3"]) is None
    assert renamed_flag("localize", ["--gray"]) is None  # never a flag of localize
    assert renamed_flag("convert", ["--results", "x"]) is None


def test_a_flag_that_was_never_there_is_still_click_s_usage_error() -> None:
    r = runner.invoke(app, ["convert", "--no-such-flag"])
    assert r.exit_code == 2
    assert "No such option: --no-such-flag" in r.output
