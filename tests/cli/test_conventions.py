"""The command line's conventions (issue 15 part 4, issue 12, issue 20): --version, -h, one name
per concept (old names are refused: test_renamed.py), defaults read from the options dataclasses,
the demo's refusal to overwrite, localize's elapsed time and same-session warning, the
wrong-session error."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from relattr_viz import __version__
from relattr_viz.cli import app
from relattr_viz.cli.defaults import default
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.errors import option_flag
from relattr_viz.localization import ProtocolConfig
from relattr_viz.stages.record import default_shown_method
from tests.helpers.cli import COMMANDS, click_command, command_options

from ..conftest import ConvertedSample

runner = CliRunner()


def _one_line_error(result, *needles: str) -> str:  # type: ignore[no-untyped-def]
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: "), lines[0]
    for n in needles:
        assert n in lines[0], lines[0]
    return str(lines[0])


# -- --version and -h ----------------------------------------------------------------------------


def test_version_prints_the_version_and_exits_0() -> None:
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0, r.output
    assert r.stdout == f"relattr-viz {__version__}\n"


def test_python_dash_m_relattr_viz_runs_the_cli() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "relattr_viz", "--version"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"relattr-viz {__version__}"


@pytest.mark.parametrize("command", [(), *((c,) for c in COMMANDS)], ids=["top", *COMMANDS])
def test_dash_h_is_help_everywhere(command: tuple[str, ...]) -> None:
    short = runner.invoke(app, [*command, "-h"])
    long = runner.invoke(app, [*command, "--help"])
    assert short.exit_code == 0, short.output
    assert "Usage:" in short.stdout
    assert short.stdout == long.stdout


# -- one name per concept ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("command", "visible"),
    [
        ("convert", ["--out", "-o"]),
        ("train-attributes", ["--out", "-o"]),
        ("convert-many", ["--out", "-o"]),
        ("localize", ["--out", "-o", "--rrd"]),
        ("localize-many", ["--out", "-o", "--rrd"]),
        ("demo", ["--out", "-o", "--rrd"]),
    ],
)
def test_the_same_names_on_every_command_and_no_hidden_ones(command: str, visible: list[str]) -> None:
    opts = command_options(command)
    for name in visible:
        assert name in opts, (command, name)
        assert not getattr(opts[name], "hidden", False), (command, name)
    assert not [name for name, p in opts.items() if getattr(p, "hidden", False)], command
    assert "--results" not in opts and "--recording" not in opts


def test_methods_help_lists_every_method() -> None:
    from relattr_viz.localization import ALL_METHODS

    for command in ("localize", "localize-many"):
        help_text = command_options(command)["--methods"].help or ""
        assert "README" not in help_text
        for m in ALL_METHODS:
            assert m in help_text, (command, m)


def test_localize_many_wants_its_output(tmp_path: Path) -> None:
    r = runner.invoke(app, ["localize-many", str(tmp_path)])
    assert r.exit_code == 2
    assert "--out" in r.output


# -- defaults come from the dataclasses ----------------------------------------------------------


def test_default_reads_a_dataclass_field_and_refuses_a_missing_one() -> None:
    assert default(ProtocolConfig, "trials") == ProtocolConfig().trials
    assert default(ProtocolConfig, "methods") == ProtocolConfig().methods
    with pytest.raises(TypeError, match="no_such"):
        default(ProtocolConfig, "no_such")


@pytest.mark.parametrize("command", ["localize", "localize-many", "demo"])
def test_protocol_defaults_are_the_configs(command: str) -> None:
    cfg = ProtocolConfig()
    params = {p.name: p.default for p in click_command(command).params}
    for name in ("trials", "classes", "prototypes", "seed", "top_k", "positive_radius"):
        if name in params:
            assert params[name] == getattr(cfg, name), (command, name)
    assert params["positive_radius"] == cfg.positive_radius


@pytest.mark.parametrize("command", ["convert", "convert-many"])
def test_convert_defaults_are_the_options(command: str) -> None:
    opts = ConvertOptions()
    params = {p.name: p.default for p in click_command(command).params}
    for name in ("camera", "scale", "grayscale", "jpeg_quality", "undistort_map", "min_distance", "every"):
        assert params[name] == getattr(opts, name), (command, name)
    assert params["max_gap_s"] == opts.max_gap_s


@pytest.mark.parametrize(
    ("command", "cls", "skip"),
    [
        ("convert", ConvertOptions, {"grid", "batch_size", "created_utc"}),
        ("localize", ProtocolConfig, {"query_block"}),
    ],
)
def test_every_option_an_error_can_name_is_a_flag_of_the_command(
    command: str, cls: type, skip: set[str]
) -> None:
    import dataclasses

    opts = command_options(command)
    for f in dataclasses.fields(cls):
        if f.name not in skip:
            assert option_flag(f.name) in opts, (command, f.name, option_flag(f.name))


def test_option_errors_name_the_flag(tmp_path: Path) -> None:
    db = tmp_path / "db.mcap"
    db.write_bytes(b"")
    r = runner.invoke(app, ["localize", str(db), str(db), "--positive-radius", "0"])
    _one_line_error(r, "--positive-radius must be")
    r = runner.invoke(app, ["demo", "-o", str(tmp_path / "d"), "--positive-radius", "-1"])
    _one_line_error(r, "--positive-radius must be")
    r = runner.invoke(
        app,
        [
            "train-attributes",
            "--osr",
            str(tmp_path),
            "-o",
            str(tmp_path / "m.safetensors"),
            "--augment-copies",
            "17",
        ],
    )
    _one_line_error(r, "--augment-copies must be in 0..16, got 17")
    assert not (tmp_path / "d").exists()


# -- --show-method follows --methods -------------------------------------------------------------


def test_the_shown_method_defaults_to_the_first_chosen_that_ranks() -> None:
    assert default_shown_method(None) == "rrs"
    assert default_shown_method(("brs",)) == "brs"
    assert default_shown_method(("nn-feature", "rrs")) == "nn-feature"
    assert default_shown_method(("chance", "abs-brs")) == "abs-brs"
    assert default_shown_method(("chance",)) == "chance"  # refused by the recording's own check


def test_localize_methods_brs_with_a_recording(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    rrd, res = tmp_path / "x.rrd", tmp_path / "r.json"
    args = ["localize", str(converted_sample.database), str(converted_sample.queries), "--trials", "2"]
    r = runner.invoke(app, [*args, "--methods", "brs", "--rrd", str(rrd), "-o", str(res), "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert rrd.stat().st_size > 1000 and res.is_file()
    assert re.fullmatch(r"done in \d+\.\d s", r.stdout.splitlines()[-1]), r.stdout
    assert "warning" not in r.stderr
    # a second run refuses to replace the results
    again = runner.invoke(app, [*args, "--methods", "brs", "-o", str(res)])
    _one_line_error(again, str(res), "already exists")
    # chance alone has nothing to show
    r = runner.invoke(app, [*args, "--methods", "chance", "--rrd", str(tmp_path / "c.rrd")])
    _one_line_error(r, "chance method has no ranking")


def test_save_rankings_keeps_enough_for_every_metric_recall(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    import json

    from relattr_viz.localization.config import METRIC_KS
    from relattr_viz.stages.localize import SAVED_RANKS

    assert max(METRIC_KS) == SAVED_RANKS
    res = tmp_path / "r.json"
    args = ["localize", str(converted_sample.database), str(converted_sample.queries), "--trials", "1"]
    args += ["--methods", "brs,nn-feature", "-o", str(res), "--save-rankings"]
    done = subprocess.run(
        [sys.executable, "-m", "relattr_viz", *args], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    data = json.loads(res.read_text())
    ranked = data["trials"][0]["rankings"]
    assert set(ranked) == {"brs", "nn-feature"}
    n_db = data["trials"][0]["n_database"]
    assert {len(row) for row in ranked["brs"]["top_utime"]} == {min(SAVED_RANKS, n_db)}
    assert data["command"] == ["relattr-viz", *args]  # what ran is in the file


# -- localize warns about one session against itself ---------------------------------------------


def test_localize_warns_when_database_and_queries_are_one_session(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    db = converted_sample.database
    base = ["--trials", "2", "--methods", "brs", "--workers", "1"]
    r = runner.invoke(app, ["localize", str(db), str(db), *base])
    assert r.exit_code == 0, r.output
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: ")]
    assert len(warnings) == 1 and "same file" in warnings[0], r.stderr
    copy = tmp_path / "copy.mcap"
    shutil.copyfile(db, copy)
    r = runner.invoke(app, ["localize", str(db), str(copy), *base])
    assert r.exit_code == 0, r.output
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: ")]
    assert len(warnings) == 1 and f"same session ({converted_sample.dates[0]})" in warnings[0], r.stderr


# -- demo refuses to overwrite -------------------------------------------------------------------


@pytest.mark.parametrize("existing", ["results.json", "2026-06-21.mcap", "demo.rrd"])
def test_demo_refuses_existing_outputs_before_any_work(tmp_path: Path, existing: str) -> None:
    out = tmp_path / "demo"
    out.mkdir()
    target = out / existing
    target.write_text("keep me")
    r = runner.invoke(app, ["demo", "-o", str(out), "--rrd", str(out / "demo.rrd"), "--frames", "5"])
    _one_line_error(r, str(target), "already exists", "--force")
    assert target.read_text() == "keep me"
    assert sorted(p.name for p in out.iterdir()) == [existing]  # no sample, no MCAP was made


# -- a wrong --session lists the sessions there are ----------------------------------------------


def test_wrong_session_lists_the_sessions_under_the_root(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=2)
    (sess.root / "images" / "2012-01-08_lb3.tar.gz").write_bytes(b"")
    r = runner.invoke(app, ["convert", str(sess.root), "-s", "2012-05-26", "-o", str(tmp_path / "x.mcap")])
    line = _one_line_error(r, "no images for session 2012-05-26", f"it holds 2012-01-08, {sess.date}")
    assert "looked for" in line
    empty = tmp_path / "empty"
    (empty / "images").mkdir(parents=True)
    (empty / "ground_truth").mkdir()
    r = runner.invoke(app, ["convert", str(empty), "-s", "2012-05-26", "-o", str(tmp_path / "x.mcap")])
    _one_line_error(r, "it holds no NCLT session")


# -- the many-session commands report like the others --------------------------------------------


def test_many_session_errors_name_the_flag_before_ray_starts(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=2)
    base = ["convert-many", str(sess.root), "-s", sess.date, "-o", str(tmp_path / "many")]
    _one_line_error(runner.invoke(app, [*base, "--session-cpus", "0"]), "--session-cpus must be > 0")
    _one_line_error(runner.invoke(app, [*base, "--max-retries", "-1"]), "--max-retries must be >= 0")
    r = runner.invoke(
        app, ["localize-many", str(tmp_path), "-o", str(tmp_path / "m.json"), "--max-retries", "-1"]
    )
    _one_line_error(r, "--max-retries must be >= 0")
    r = runner.invoke(app, ["localize-many", str(tmp_path), "-o", str(tmp_path / "m.json"), "--rrd", "m.txt"])
    _one_line_error(r, "must end in .rrd")
    r = runner.invoke(
        app, ["localize-many", str(tmp_path), "-o", str(tmp_path / "m.json"), "--positive-radius", "0"]
    )
    _one_line_error(r, "--positive-radius must be")
    assert not (tmp_path / "many").exists() and not (tmp_path / "m.json").exists()
