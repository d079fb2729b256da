"""The long-term matrix's reading aids: the time-gap slope only where it means something, short
failure reasons, session labels that tell sessions apart, and matrix.json against its schema."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from relattr_viz.localization import ProtocolConfig
from relattr_viz.runs.matrix import (
    MADE_UP_BEFORE_US,
    MATRIX_SCHEMA_VERSION,
    REASON_CHARS,
    Cell,
    MatrixRun,
    SessionEntry,
    short_reason,
    write_matrix,
)
from relattr_viz.viz.matrix_view import (
    MIN_SLOPE_SPAN_DAYS,
    method_trends,
    session_labels,
    shown_methods,
)
from relattr_viz.viz.static import method_colors
from tests.helpers.paths import REPO

SCHEMA = REPO / "schemas" / "localize-matrix.schema.json"
DAY = 86_400_000_000
REAL = 15_340 * DAY  # 2012-01-01
GRID_ERROR = (
    "/x/q.mcap: the two sessions use different place-class grids ({'east_min': 1.0, 'east_max': 2.0, "
    "'north_min': 0.0, 'north_max': 5.0, 'cols': 10, 'rows': 10} vs {'east_min': 7.0, 'east_max': 9.0, "
    "'north_min': 0.0, 'north_max': 5.0, 'cols': 10, 'rows': 10}); convert the queries with "
    "--grid-from /x/db.mcap"
)


def _summary(value: float) -> dict[str, Any]:
    return {
        "brs": {"map_mean": value, "map_std": 0.01, "chance_mean": 0.2},
        "rrs": {"map_mean": value / 2, "map_std": 0.02, "chance_mean": 0.2},
    }


def _run(starts: list[int], failed: bool = False) -> MatrixRun:
    grid = {"east_min": 0.0, "east_max": 1.0, "north_min": 0.0, "north_max": 1.0, "cols": 2, "rows": 1}
    sessions = tuple(
        SessionEntry(Path(f"/x/{i}.mcap"), f"data/s{i}/images", t, grid=grid) for i, t in enumerate(starts)
    )
    cells = [Cell(0, 1, {"summary": _summary(0.6)}), Cell(1, 0, {"summary": _summary(0.5)})]
    if len(starts) > 2:
        cells += [Cell(0, 2, {"summary": _summary(0.3)}), Cell(2, 0, {"summary": _summary(0.35)})]
    if failed:
        cells.append(Cell(1, 2, error=GRID_ERROR + "\nTraceback: more lines"))
    methods = ("brs", "brs-pointwise", "rrs")
    return MatrixRun(sessions, tuple(cells), ProtocolConfig(methods=methods), 1.0)


def test_the_slope_needs_real_times() -> None:
    made_up = _run([1_000_000, 1_000_000 + 31_000 * 1_000_000, 2_000_000])  # a VPR folder's made-up times
    assert all(s.made_up_time for s in made_up.sessions)
    assert all(made_up.gap_days(c) is None for c in made_up.cells)
    for t in method_trends(made_up):
        assert t.slope_per_100_days is None and "made up" in t.slope_note
    assert not SessionEntry(Path("a"), "a", MADE_UP_BEFORE_US).made_up_time


def test_the_slope_needs_gaps_over_a_few_days() -> None:
    close = _run([REAL, REAL + int(0.36 * DAY), REAL + int(0.1 * DAY)])
    for t in method_trends(close):
        assert t.slope_per_100_days is None and "span 0.3 days (a slope needs 3 or more)" in t.slope_note
    far = _run([REAL, REAL + 100 * DAY, REAL + int(MIN_SLOPE_SPAN_DAYS * DAY) + 300 * DAY])
    brs = next(t for t in method_trends(far) if t.method == "brs")
    # gaps 100, 100, 303, 303 days: mAP 0.6, 0.5 then 0.3, 0.35
    assert brs.slope_per_100_days == pytest.approx((0.325 - 0.55) / 2.03, rel=1e-3) and not brs.slope_note


def test_failure_reasons_are_one_short_line() -> None:
    reason = short_reason(GRID_ERROR + "\nTraceback: more lines")
    assert reason == (
        "/x/q.mcap: the two sessions use different place-class grids; "
        "convert the queries with --grid-from /x/db.mcap"
    )
    long = short_reason("/a/file.mcap: " + "x" * 500 + "; it may be truncated")
    assert len(long) == REASON_CHARS and "…" in long
    assert long.startswith("/a/file.mcap: ") and long.endswith("; it may be truncated")
    assert short_reason("nested {'a': {'b': 1}} here") == "nested {…} here"


def test_session_labels_tell_the_sessions_apart() -> None:
    names = [
        "essex3in1/images/test/database",
        "essex3in1/images/test/queries",
        "sped/images/test/database",
        "sped/images/test/queries",
    ]
    assert session_labels(names) == [
        "essex3in1/database",
        "essex3in1/queries",
        "sped/database",
        "sped/queries",
    ]
    assert session_labels(["2012-01-08", "2012-02-04"]) == ["2012-01-08", "2012-02-04"]
    assert session_labels(["a/very-long-session-name-here", "b/x"]) == ["a/very-long-sessi…", "b/x"]
    colours = method_colors([f"m{i}" for i in range(10)])
    assert len(set(colours.values())) == 10  # no two methods alike


@pytest.fixture(scope="module")
def validator() -> jsonschema.protocols.Validator:
    schema = json.loads(SCHEMA.read_text())
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


@pytest.fixture
def written(tmp_path: Path) -> dict[str, Any]:
    run = _run([REAL, REAL + 14 * DAY, 1_000_000], failed=True)
    out = write_matrix(run, tmp_path / "matrix.json", command=["relattr-viz", "localize-many"])
    data: dict[str, Any] = json.loads(out.read_text())
    return data


def test_matrix_json_validates_and_holds_every_session(
    validator: jsonschema.protocols.Validator, written: dict[str, Any]
) -> None:
    validator.validate(written)
    assert written["schema_version"] == MATRIX_SCHEMA_VERSION
    assert [s["times"] for s in written["sessions"]] == ["real", "real", "made-up"]
    assert all(s["grid"]["cols"] == 2 for s in written["sessions"])  # every session's grid
    (bad,) = written["failed"]
    assert "\n" not in bad["error"] and "{" not in bad["error"]
    cell = next(c for c in written["cells"] if "error" in c)
    assert cell["detail"].startswith(GRID_ERROR) and cell["gap_days"] is None
    assert [c["gap_days"] for c in written["cells"][:2]] == [14.0, -14.0]


def test_brs_pointwise_folded_in_every_cell_is_not_a_method_of_the_view() -> None:
    assert shown_methods(_run([REAL, REAL + DAY])) == ["brs", "rrs"]


@pytest.mark.parametrize(
    "damage",
    [
        lambda d: d.pop("schema_version"),
        lambda d: d.update(schema_version=0),
        lambda d: d["sessions"][0].pop("grid"),
        lambda d: d["sessions"][0].update(times="guessed"),
        lambda d: d["failed"][0].update(error="line one\nline two"),
        lambda d: d["failed"][0].update(error="x" * 161),
        lambda d: d["cells"][0].pop("summary"),
        lambda d: d["matrix"]["methods"].update(nope={"map_mean": [], "map_std": [], "chance_mean": []}),
    ],
)
def test_the_schema_rejects_a_damaged_matrix(
    validator: jsonschema.protocols.Validator, written: dict[str, Any], damage: Any
) -> None:
    bad = copy.deepcopy(written)
    damage(bad)
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(bad)


def test_failure_count_is_not_copied_from_a_copy() -> None:
    run = _run([REAL, REAL + DAY], failed=False)
    assert copy.deepcopy(run.to_dict()) == run.to_dict()


def test_only_sessions_on_one_grid_are_paired_by_default() -> None:
    """Two VPR datasets in one run: their own database/queries pairs, not the pairs across them
    (which could only fail); an unreadable session is still paired, so that it is reported."""
    from relattr_viz.errors import ConfigError
    from relattr_viz.runs.matrix import resolve_pairs

    a, b = {"cells": [10, 10], "bounds": [0, 1, 0, 1]}, {"cells": [10, 10], "bounds": [0, 2, 0, 2]}
    entries = [
        SessionEntry(Path("essex_db.mcap"), "essex/database", grid=a),
        SessionEntry(Path("essex_q.mcap"), "essex/queries", grid=a),
        SessionEntry(Path("sped_db.mcap"), "sped/database", grid=b),
        SessionEntry(Path("sped_q.mcap"), "sped/queries", grid=b),
    ]
    assert resolve_pairs(entries, []) == [(0, 1), (1, 0), (2, 3), (3, 2)]
    broken = [*entries[:2], SessionEntry(Path("x.mcap"), "x", error="truncated")]
    assert (0, 2) in resolve_pairs(broken, []) and (2, 1) in resolve_pairs(broken, [])
    assert resolve_pairs(entries, ["essex/database:sped/queries"]) == [(0, 3)]  # named: as asked
    with pytest.raises(ConfigError, match="share a place-class grid"):
        resolve_pairs([entries[0], entries[2]], [])
