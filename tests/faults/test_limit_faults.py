"""Numbers and resources at their bounds (relattr_viz/limits.py, progress.py): options out of range,
capped trials, top-k and workers, plain progress lines when stderr is not a terminal."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import ConvertedSample
from tests.helpers.cli import cli, sole_error_line
from tests.helpers.faults import MakeSession, convert_cli, no_output

pytestmark = pytest.mark.faults


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--max-gap-s", "inf"),
        ("--max-gap-s", "nan"),
        ("--max-gap-s", "1e300"),
        ("--min-distance", "nan"),
        ("--min-distance", "inf"),
    ],
)
def test_option_values_out_of_range(
    make_session: MakeSession, tmp_path: Path, option: str, value: str
) -> None:
    """issue 14 #8 (--max-gap inf/nan) and mine (1e300: an int overflow; --min-distance nan: off)."""
    sess = make_session(n_frames=2)
    out = tmp_path / "x.mcap"
    sole_error_line(convert_cli(sess, out, option, value), option, "must be in")
    no_output(out)


# -- 9. resource limits ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--trials", 10**9], "--trials must be in 1..100000"),
        (["--top-k", 10**6], "--top-k must be in 1..100"),
        (["--workers", 1000], "--workers must be between 1 and"),
    ],
)
def test_resource_options_are_capped(
    converted_sample: ConvertedSample, args: list[object], needle: str
) -> None:
    """issue 14 #10 (--trials 1e9 ran for hours; --workers had no cap) and mine (--top-k 1e6)."""
    r = cli("localize", converted_sample.database, converted_sample.queries, *args)
    sole_error_line(r, needle)


def test_workers_cap_is_one_rule_for_every_command(make_session: MakeSession, tmp_path: Path) -> None:
    sess = make_session(n_frames=2)
    from relattr_viz.limits import available_cores

    n = available_cores() + 1
    wording = f"--workers must be between 1 and {n - 1}"
    r = cli("convert", sess.root, "-s", sess.date, "-o", tmp_path / "x.mcap", "--workers", n)
    sole_error_line(r, wording)
    sole_error_line(
        cli("convert", sess.root, "-s", sess.date, "-o", tmp_path / "x.mcap", "--workers", 0), wording
    )
    sole_error_line(cli("demo", "--out", tmp_path / "demo", "--workers", n), wording)
    assert not (tmp_path / "demo").exists()


def test_long_localize_prints_plain_progress_when_not_a_terminal(
    converted_sample: ConvertedSample, monkeypatch: pytest.MonkeyPatch
) -> None:
    """issue 14 #10: with stderr not a terminal, nothing showed how far a long run had got."""
    monkeypatch.setenv("RELATTR_VIZ_PROGRESS_SECONDS", "0")
    r = cli(
        "localize", converted_sample.database, converted_sample.queries, "--trials", 4, "--methods", "brs"
    )
    assert r.exit_code == 0, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("localize: ")]
    assert lines[0].startswith("localize: 1/4 (25 %), ") and "elapsed, ETA " in lines[0], lines
    assert lines[-1].startswith("localize: 4/4 (100 %)"), lines


def test_plain_progress_spacing() -> None:
    from relattr_viz.cli.progress import _PlainProgress

    now = [0.0]
    p = _PlainProgress(10.0, clock=lambda: now[0])
    got = []
    for done in range(1, 101):
        now[0] = done * 0.5
        got.append(p.line("localize", done, 100))
    shown = [(i + 1, t) for i, t in enumerate(got) if t is not None]
    assert [d for d, _ in shown] == [21, 41, 61, 81, 100]  # every 10 s of the 50, and the end
    assert shown[0][1] == "localize: 21/100 (21 %), 0:00:10 elapsed, ETA 0:00:37"
