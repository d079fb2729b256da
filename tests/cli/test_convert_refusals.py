"""convert's refusals name the fix (issue 22): no dataset, a layout it does not read, one place's
folder of a place = subfolder dataset, and several sessions at once (that is convert-many)."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from relattr_viz.cli import app
from tests.helpers.paths import shared_path

runner = CliRunner()


def _error(args: list[str]) -> str:
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert "--session is required" not in lines[0]
    return lines[0]


def test_a_bare_convert_lists_the_layouts(tmp_path: Path) -> None:
    line = _error(["convert", "-o", str(tmp_path / "x.mcap")])
    for layout in (
        "NCLT dataset root",
        "VPR image folder",
        "place = subfolder",
        "same file name",
        "VPR-Bench",
    ):
        assert layout in line
    assert not (tmp_path / "x.mcap").exists()


def test_several_sessions_are_refused_and_point_at_convert_many(tmp_path: Path) -> None:
    line = _error(
        ["convert", str(tmp_path), "-s", "2012-04-29", "-s", "2012-08-04", "-o", str(tmp_path / "many")]
    )
    assert "--session is given 2 times" in line
    assert "convert-many ROOT -s 2012-04-29 -s 2012-08-04" in line
    assert not (tmp_path / "many").exists()


def test_one_webcams_place_folder_says_what_to_convert(tmp_path: Path) -> None:
    root = shared_path("data", "webcams-daynight")
    line = _error(["convert", str(root / "00000850" / "day"), "-o", str(tmp_path / "d.mcap")])
    assert f"relattr-viz convert {root} --condition day" in line
