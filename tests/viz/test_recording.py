"""The Rerun recording (relattr_viz/viz/recording.py): write recordings of small synthetic runs and
read them back; checks before any work, sinks and viewers, and no file left on failure."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from relattr_viz.errors import ConfigError, DatasetError, OutputError
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import (
    DescriptorSet,
    ProtocolConfig,
    explain_trial,
    run_protocol,
)
from relattr_viz.viz.recording import check_request, visualize
from relattr_viz.viz.session import SessionView
from tests.helpers.recording import K, Run, chunks, synthetic_session, times_of, write_recording

RERUN_BIN = Path(sys.executable).with_name("rerun")


def test_recording_has_the_expected_tree_and_contents(run: Run, tmp_path: Path, strict: None) -> None:
    path = write_recording(run, tmp_path / "rec.rrd")
    assert not list(tmp_path.glob(".*partial*")), "the temporary sibling must be renamed away"
    store = RrdReader(path).store()
    entities = set(store.schema().entity_paths())
    expected = {
        "/map/grid",
        "/map/trial_cells",
        "/map/trial_cells/labels",
        "/map/database",
        "/map/queries",
        "/map/prototypes",
        "/map/query/position",
        "/map/query/matches",
        "/map/query/match_points",
        "/geo/database",
        "/geo/queries",
        "/geo/query",
        "/geo/matches",
        "/query/image",
        "/query/frame",
        "/query/info",
        "/rank_matrix/image",
        "/rank_matrix/values",
        "/rank_matrix/rows",
        "/matches/first_correct/image",
        "/queries_by_ap",
        "/plots/ap/running",
        "/plots/ap/query",
        "/plots/trial_map/brs",
        "/plots/trial_map/chance",
        "/summary",
        *{f"/matches/rank_{r}/{leaf}" for r in range(1, K + 1) for leaf in ("image", "frame")},
    }
    assert expected <= entities, sorted(expected - entities)
    assert "/matches/rank_4/image" not in entities
    assert "/map/grid/labels" not in entities  # only the trial's cells are labelled
    assert not [
        e for e in entities if e.startswith("/methods/") or e.startswith("/pr_curve")
    ]  # not asked for

    # the grid: one static Boxes2D with one box per cell
    (grid_chunk,) = chunks(path, "/map/grid")
    assert grid_chunk.is_static  # type: ignore[attr-defined]
    batch = grid_chunk.to_record_batch()  # type: ignore[attr-defined]
    assert len(batch.column("Boxes2D:half_sizes")[0]) == run.grid.num_classes
    assert len(batch.column("Boxes2D:class_ids")[0]) == 100
    (cells_chunk,) = chunks(path, "/map/trial_cells")
    assert cells_chunk.to_record_batch().column("Boxes2D:class_ids")[0].as_py() == [12, 57]  # type: ignore[attr-defined]

    # the query timeline: one entry per shown query, also on the utime timeline
    n = len(run.detail.queries)
    for entity in ("/query/image", "/map/query/position", "/plots/ap/running", "/rank_matrix/image"):
        assert sorted(times_of(path, entity, "query")) == list(range(n)), entity  # type: ignore[type-var]
    assert len(times_of(path, "/query/image", "utime")) == n

    # each query has its k matches
    for r in range(1, K + 1):
        rows = sum(c.num_rows for c in chunks(path, f"/matches/rank_{r}/image"))  # type: ignore[attr-defined]
        assert rows == n
    lines = [
        len(v)
        for c in chunks(path, "/map/query/matches")
        if not c.is_static  # type: ignore[attr-defined]
        for v in c.to_record_batch().column("LineStrips2D:strips").to_pylist()  # type: ignore[attr-defined]
    ]
    assert lines == [K] * n

    # per-trial mAP on the trial timeline, one series per method
    assert times_of(path, "/plots/trial_map/brs", "trial") == [0, 1]

    # the summary holds the results table
    (summary,) = chunks(path, "/summary")
    (text,) = summary.to_record_batch().column("TextDocument:text")[0].as_py()  # type: ignore[attr-defined]
    assert "mAP (mean ± std over trials)" in text and "0.700 ± 0.000" in text and "bytes/descr." in text
    assert text.startswith("**Reading it.**") and "descriptor distance" in text  # help first, above the fold


def test_rerun_cli_verifies_the_file(run: Run, tmp_path: Path) -> None:
    if not RERUN_BIN.exists():
        pytest.skip(f"no rerun binary at {RERUN_BIN}")
    path = write_recording(run, tmp_path / "rec.rrd")
    proc = subprocess.run(
        [str(RERUN_BIN), "rrd", "verify", str(path)],
        env={**os.environ, "CI": "true"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_unwritable_path_fails_before_any_work(run: Run, tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="cannot create the output folder"):
        visualize(run.grid, run.database, run.queries, run.results, run.detail, blocker / "rec.rrd")
    existing = tmp_path / "old.rrd"
    existing.write_bytes(b"old")
    with pytest.raises(OutputError, match="already exists"):
        visualize(run.grid, run.database, run.queries, run.results, run.detail, existing)
    assert existing.read_bytes() == b"old"
    with pytest.raises(OutputError, match=r"\.rrd"):
        visualize(run.grid, run.database, run.queries, run.results, run.detail, tmp_path / "rec.mcap")
    assert run.queries.jpeg.calls == 0  # type: ignore[attr-defined]
    assert run.database.jpeg.calls == 0  # type: ignore[attr-defined]


def test_force_replaces(run: Run, tmp_path: Path) -> None:
    existing = tmp_path / "old.rrd"
    existing.write_bytes(b"old")
    write_recording(run, existing, force=True)
    assert existing.stat().st_size > 1000


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"method": "rrs"}, "method 'rrs' is not in this run"),
        ({"method": "chance"}, "chance method has no ranking"),
        ({"trial_index": 5}, "trial 5 is not in this run"),
        ({"cells": (13, 88)}, "differ from trial 0"),
    ],
)
def test_unknown_method_or_trial_fails_before_any_work(
    run: Run, tmp_path: Path, change: dict[str, object], message: str
) -> None:
    detail = replace(run.detail, **change)  # type: ignore[arg-type]
    out = tmp_path / "rec.rrd"
    with pytest.raises(ConfigError, match=message):
        visualize(run.grid, run.database, run.queries, run.results, detail, out)
    assert not out.exists()
    assert not list(tmp_path.iterdir())
    assert run.queries.jpeg.calls == 0  # type: ignore[attr-defined]


def test_needs_a_sink_and_at_most_one_viewer(run: Run, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="give an output path"):
        visualize(run.grid, run.database, run.queries, run.results, run.detail)
    with pytest.raises(ConfigError, match="not both"):
        visualize(
            run.grid, run.database, run.queries, run.results, run.detail, spawn=True, connect="rerun+http://x"
        )


@pytest.mark.slow  # Rerun's gRPC client tries for about 10 s before it gives up
def test_unreachable_viewer_is_an_output_error_and_leaves_no_file(run: Run, tmp_path: Path) -> None:
    out = tmp_path / "tee.rrd"
    with pytest.raises(OutputError, match="Rerun viewer"):
        visualize(
            run.grid,
            run.database,
            run.queries,
            run.results,
            run.detail,
            out,
            connect="rerun+http://127.0.0.1:9/proxy",
        )
    assert not list(tmp_path.iterdir())


def test_check_request_before_a_run(tmp_path: Path) -> None:
    config = ProtocolConfig(trials=3, methods=("brs", "rrs", "chance"))
    assert check_request(tmp_path / "a.rrd", trial=2, method="rrs", config=config) == tmp_path / "a.rrd"
    assert check_request(None, trial=0, method="brs", config=config, spawn=True) is None
    with pytest.raises(ConfigError, match="trial 3 is not"):
        check_request(tmp_path / "a.rrd", trial=3, method="rrs", config=config)
    with pytest.raises(ConfigError, match="method 'nn-feature' is not in this run"):
        check_request(tmp_path / "a.rrd", trial=0, method="nn-feature", config=config)


def test_interrupted_run_leaves_no_file(run: Run, tmp_path: Path) -> None:
    def broken(rows: Sequence[int]) -> dict[int, bytes]:
        return {}

    queries = replace(run.queries, jpeg=broken)
    out = tmp_path / "rec.rrd"
    with pytest.raises(DatasetError, match="no JPEG for row"):
        visualize(run.grid, run.database, queries, run.results, run.detail, out)
    assert not list(tmp_path.iterdir()), "neither the final file nor a partial sibling may remain"


def test_end_to_end_with_the_protocol(tmp_path: Path, strict: None) -> None:
    """The real run_protocol + explain_trial outputs fit the recording as they are."""
    grid = PlaceGrid()
    rng = np.random.default_rng(1)
    cells = (11, 22, 33, 44)
    db = synthetic_session("db", cells, 6, grid, "db")
    q = synthetic_session("q", cells, 3, grid, "q")

    def descriptors(view: SessionView) -> DescriptorSet:
        cls = np.asarray(view.class_id)
        scores = (np.where(cls < 0, 0, cls)[:, None] * 0.1 + rng.normal(0, 0.5, (cls.size, 6))).astype(
            np.float32
        )
        return DescriptorSet(view.utime, view.x_north, view.y_east, cls, scores)

    config = ProtocolConfig(trials=3, classes=3, prototypes=3, methods=("brs", "rrs", "chance"), top_k=4)
    dds, qds = descriptors(db), descriptors(q)
    results = run_protocol(dds, qds, config)
    detail = explain_trial(dds, qds, config, trial_index=1, method="rrs")
    out = visualize(grid, db, q, results, detail, tmp_path / "e2e.rrd", thumbnail_width=64)
    assert out is not None and out.exists()
    entities = set(RrdReader(out).store().schema().entity_paths())
    assert {f"/matches/rank_{r}/image" for r in range(1, 5)} <= entities


def test_a_query_with_fewer_matches_clears_the_empty_slots(run: Run, tmp_path: Path, strict: None) -> None:
    last = run.detail.queries[-1]
    short = replace(
        last,
        top_indices=last.top_indices[:2],
        top_distances=last.top_distances[:2],
        top_correct=last.top_correct[:2],
    )
    run.detail = replace(run.detail, queries=(*run.detail.queries[:-1], short))
    path = write_recording(run, tmp_path / "short.rrd")
    n = len(run.detail.queries)
    assert sorted(times_of(path, "/matches/rank_2/image", "query")) == list(range(n))  # type: ignore[type-var]
    assert sorted(times_of(path, "/matches/rank_3/image", "query")) == list(range(n - 1))  # type: ignore[type-var]
    assert times_of(path, "/matches/rank_3", "query") == [n - 1]  # the Clear
