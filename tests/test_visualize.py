"""The Rerun recording stage: write recordings of small synthetic runs and read them back."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from rerun.chunk import RrdReader

from relattr_viz.errors import ConfigError, DatasetError, OutputError
from relattr_viz.geo import NCLT_GEO
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import (
    DescriptorSet,
    LocalizationResults,
    MethodTrialMetrics,
    ProtocolConfig,
    QueryDetail,
    TrialDetail,
    TrialResult,
    TrialSample,
    explain_trial,
    run_protocol,
)
from relattr_viz.viz.blueprint import build_blueprint
from relattr_viz.viz.columns import jpeg_size, make_thumbnail
from relattr_viz.viz.paths import map_xy
from relattr_viz.viz.recording import check_request, visualize
from relattr_viz.viz.session import SessionView, session_view

RERUN_BIN = Path(sys.executable).with_name("rerun")
K = 3


def _jpeg(text: str, size: tuple[int, int] = (320, 240)) -> bytes:
    img = np.full((size[1], size[0], 3), 90, dtype=np.uint8)
    cv2.putText(img, text, (10, size[1] // 2), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return bytes(buf.tobytes())


class Reader:
    """A JPEG reader that counts its calls (to prove that a failed check did no work)."""

    def __init__(self, n: int, prefix: str) -> None:
        self.images = {i: _jpeg(f"{prefix}{i}") for i in range(n)}
        self.calls = 0

    def __call__(self, rows: Sequence[int]) -> dict[int, bytes]:
        self.calls += 1
        return {int(r): self.images[int(r)] for r in rows}


def _session(name: str, cells: Sequence[int], per_cell: int, grid: PlaceGrid, prefix: str) -> SessionView:
    """``per_cell`` images in each cell, at points spread inside it, and one outside the grid."""
    xs: list[float] = []
    ys: list[float] = []
    for c in cells:
        e0, n0, e1, n1 = grid.cell_bounds(c)
        for j in range(per_cell):
            f = (j + 1) / (per_cell + 1)
            ys.append(e0 + f * (e1 - e0))
            xs.append(n0 + (1 - f) * (n1 - n0))
    xs.append(grid.north_max + 50.0)
    ys.append(grid.east_max + 50.0)
    x = np.array(xs)
    y = np.array(ys)
    n = x.size
    return SessionView(
        name=name,
        utime=(1_335_000_000_000_000 + 250_000 * np.arange(n)).astype(np.int64),
        x_north=x,
        y_east=y,
        class_id=grid.classify(x, y),
        jpeg=Reader(n, prefix),
    )


@dataclass
class Run:
    grid: PlaceGrid
    database: SessionView
    queries: SessionView
    results: LocalizationResults
    detail: TrialDetail


@pytest.fixture
def run() -> Run:
    """A 10 x 10 grid, 4 cells with 5 database and 3 query images each, 2 trials of brs + chance."""
    grid = PlaceGrid()
    cells = (12, 13, 57, 88)
    db = _session("db (database)", cells, 5, grid, "db")
    q = _session("q (queries)", cells, 3, grid, "q")
    config = ProtocolConfig(trials=2, classes=2, prototypes=2, methods=("brs", "chance"), top_k=K)
    m = {"brs": MethodTrialMetrics(0.7, 0.5, 0.8, 1.0), "chance": MethodTrialMetrics(0.5, 0.5, 0.5, 1.0)}
    trials = (
        TrialResult(TrialSample(0, (12, 57), (0, 10)), 10, 6, m),
        TrialResult(TrialSample(1, (13, 88), (5, 15)), 10, 6, m),
    )
    summary = {
        name: {
            "map_mean": v.map,
            "map_std": 0.0,
            "chance_mean": v.chance,
            "recall_at_1": v.recall_at_1,
            "recall_at_5": v.recall_at_5,
            "bytes_per_descriptor": 1.0 if name == "brs" else 0.0,
        }
        for name, v in m.items()
    }
    results = LocalizationResults(config, trials, summary, 1, 1, cells, False)
    db_rows = {12: list(range(0, 5)), 57: list(range(10, 15))}
    queries = []
    for qi, cell in [(0, 12), (1, 12), (2, 12), (6, 57), (7, 57), (8, 57)]:
        other = 57 if cell == 12 else 12
        top = np.array([db_rows[cell][0], db_rows[other][1], db_rows[cell][2]], dtype=np.int64)
        queries.append(
            QueryDetail(
                query_index=qi,
                query_class=cell,
                top_indices=top,
                top_distances=np.array([1.0, 2.0, 2.5]),
                top_correct=np.array([True, False, True]),
                average_precision=0.5 + 0.05 * qi,
                rank_matrix=np.arange(6, dtype=np.uint8).reshape(2, 3) % 3,
            )
        )
    detail = TrialDetail(0, "brs", (12, 57), (0, 10), tuple(queries))
    return Run(grid, db, q, results, detail)


def _write(run: Run, path: Path, **kw: object) -> Path:
    out = visualize(run.grid, run.database, run.queries, run.results, run.detail, path, **kw)  # type: ignore[arg-type]
    assert out == path
    return path


def _chunks(path: Path, entity: str) -> list[object]:
    return [c for c in RrdReader(path).store().stream().to_chunks() if c.entity_path == entity]


def _times(path: Path, entity: str, timeline: str) -> list[object]:
    """Every value of ``timeline`` in the entity's temporal (non-static) chunks."""
    return [
        v
        for c in _chunks(path, entity)
        if not c.is_static  # type: ignore[attr-defined]
        for v in c.to_record_batch().column(timeline).to_pylist()  # type: ignore[attr-defined]
    ]


def test_recording_has_the_expected_tree_and_contents(run: Run, tmp_path: Path, strict: None) -> None:
    path = _write(run, tmp_path / "rec.rrd")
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
    (grid_chunk,) = _chunks(path, "/map/grid")
    assert grid_chunk.is_static  # type: ignore[attr-defined]
    batch = grid_chunk.to_record_batch()  # type: ignore[attr-defined]
    assert len(batch.column("Boxes2D:half_sizes")[0]) == run.grid.num_classes
    assert len(batch.column("Boxes2D:class_ids")[0]) == 100
    (cells_chunk,) = _chunks(path, "/map/trial_cells")
    assert cells_chunk.to_record_batch().column("Boxes2D:class_ids")[0].as_py() == [12, 57]  # type: ignore[attr-defined]

    # the query timeline: one entry per shown query, also on the utime timeline
    n = len(run.detail.queries)
    for entity in ("/query/image", "/map/query/position", "/plots/ap/running", "/rank_matrix/image"):
        assert sorted(_times(path, entity, "query")) == list(range(n)), entity  # type: ignore[type-var]
    assert len(_times(path, "/query/image", "utime")) == n

    # each query has its k matches
    for r in range(1, K + 1):
        rows = sum(c.num_rows for c in _chunks(path, f"/matches/rank_{r}/image"))  # type: ignore[attr-defined]
        assert rows == n
    lines = [
        len(v)
        for c in _chunks(path, "/map/query/matches")
        if not c.is_static  # type: ignore[attr-defined]
        for v in c.to_record_batch().column("LineStrips2D:strips").to_pylist()  # type: ignore[attr-defined]
    ]
    assert lines == [K] * n

    # per-trial mAP on the trial timeline, one series per method
    assert _times(path, "/plots/trial_map/brs", "trial") == [0, 1]

    # the summary holds the results table
    (summary,) = _chunks(path, "/summary")
    (text,) = summary.to_record_batch().column("TextDocument:text")[0].as_py()  # type: ignore[attr-defined]
    assert "mAP (mean ± std over trials)" in text and "0.700 ± 0.000" in text and "bytes/descr." in text
    assert text.startswith("**Reading it.**") and "descriptor distance" in text  # help first, above the fold


def test_rerun_cli_verifies_the_file(run: Run, tmp_path: Path) -> None:
    if not RERUN_BIN.exists():
        pytest.skip(f"no rerun binary at {RERUN_BIN}")
    path = _write(run, tmp_path / "rec.rrd")
    proc = subprocess.run(
        [str(RERUN_BIN), "rrd", "verify", str(path)],
        env={**os.environ, "CI": "true"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_blueprint_is_built_from_the_data(run: Run) -> None:
    import rerun.blueprint as rrb

    bp = build_blueprint(run.grid, 7, ("brs", "rrs"))
    assert isinstance(bp, rrb.Blueprint)


def test_map_puts_north_up_and_east_right() -> None:
    xy = map_xy([0.0, 10.0], [0.0, 5.0])
    assert xy[1, 0] > xy[0, 0]  # east is to the right
    assert xy[1, 1] < xy[0, 1]  # north is up: screen y points down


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
    _write(run, existing, force=True)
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


def test_session_view_of_a_loaded_session(run: Run) -> None:
    v = run.database
    ds = DescriptorSet(v.utime, v.x_north, v.y_east, v.class_id, np.zeros((len(v), 2), np.float32))
    fixes = np.stack([np.linspace(42.0, 42.1, len(v)), np.full(len(v), -83.7)], axis=1)
    loaded = SimpleNamespace(
        session="2012-03-31", descriptors=ds, jpeg=v.jpeg, geo=NCLT_GEO, latlon=lambda: fixes
    )
    view = session_view(loaded, "database")  # type: ignore[arg-type]
    assert view.name == "2012-03-31 (database)"
    assert len(view) == len(v) and view.jpeg is v.jpeg
    # the map view shows the session's GPS fixes, not positions recomputed from the NCLT origin
    np.testing.assert_array_equal(view.lat_lon(), fixes)


def test_interrupted_run_leaves_no_file(run: Run, tmp_path: Path) -> None:
    def broken(rows: Sequence[int]) -> dict[int, bytes]:
        return {}

    queries = replace(run.queries, jpeg=broken)
    out = tmp_path / "rec.rrd"
    with pytest.raises(DatasetError, match="no JPEG for row"):
        visualize(run.grid, run.database, queries, run.results, run.detail, out)
    assert not list(tmp_path.iterdir()), "neither the final file nor a partial sibling may remain"


def test_session_view_checks_shapes() -> None:
    with pytest.raises(DatasetError, match="x_north has shape"):
        SessionView("s", np.zeros(3, np.int64), np.zeros(2), np.zeros(3), np.zeros(3, np.int32), lambda r: {})


def test_thumbnail_keeps_aspect_and_reads_size() -> None:
    data = _jpeg("x", (640, 480))
    assert jpeg_size(data) == (640, 480)
    t = make_thumbnail(data, 160)
    assert (t.width, t.height) == (160, 120)
    assert jpeg_size(t.jpeg) == (160, 120)
    small = make_thumbnail(_jpeg("y", (100, 50)), 160)
    assert (small.width, small.height) == (160, 80)
    with pytest.raises(DatasetError, match="not a decodable JPEG"):
        make_thumbnail(b"\xff\xd8garbage", 160)


def test_end_to_end_with_the_protocol(tmp_path: Path, strict: None) -> None:
    """The real run_protocol + explain_trial outputs fit the recording as they are."""
    grid = PlaceGrid()
    rng = np.random.default_rng(1)
    cells = (11, 22, 33, 44)
    db = _session("db", cells, 6, grid, "db")
    q = _session("q", cells, 3, grid, "q")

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
    path = _write(run, tmp_path / "short.rrd")
    n = len(run.detail.queries)
    assert sorted(_times(path, "/matches/rank_2/image", "query")) == list(range(n))  # type: ignore[type-var]
    assert sorted(_times(path, "/matches/rank_3/image", "query")) == list(range(n - 1))  # type: ignore[type-var]
    assert _times(path, "/matches/rank_3", "query") == [n - 1]  # the Clear


def test_the_geo_view_zooms_out_to_fit_a_larger_grid() -> None:
    from relattr_viz.viz.blueprint import map_zoom

    assert map_zoom(PlaceGrid(), 42.29) == 15.0 == map_zoom(PlaceGrid(), None)  # NCLT's campus as before
    wide = map_zoom(PlaceGrid(-1200, 1200, -400, 400), 51.45)  # a VPR set 2.4 km across
    assert 13.0 <= wide < 15.0 and map_zoom(PlaceGrid(-5e4, 5e4, -5e4, 5e4), 37.7) < wide
