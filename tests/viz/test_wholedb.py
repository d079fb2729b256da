"""The recording's whole-database view: bars per method, and each query's whole-database matches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from relattr_viz.localization import ProtocolConfig
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.localization.wholedb import whole_database_matches
from relattr_viz.runs.localize import LocalizeRun, localize
from relattr_viz.stages.record import RecordOptions, run_record
from relattr_viz.viz.explain import whole_database_view
from relattr_viz.viz.wholedb import INFO, MAP, RECALL
from tests.conftest import ConvertedSample
from tests.helpers.recording import column

METHODS = ("brs", "nn-feature", "chance")


@pytest.fixture(scope="module")
def run(converted_sample: ConvertedSample) -> LocalizeRun:
    config = ProtocolConfig(trials=1, classes=4, prototypes=4, methods=METHODS, top_k=3)
    return localize(
        converted_sample.database,
        converted_sample.queries,
        config,
        workers=1,
        whole_database=WholeDatabaseConfig(draws=2),
    )


def test_the_recording_shows_the_whole_database_view(run: LocalizeRun, tmp_path: Path) -> None:
    out = run_record(run, RecordOptions(rrd=tmp_path / "w.rrd", trial=0, method="brs"), pr_curves={})
    assert out is not None
    entities = set(RrdReader(out).store().schema().entity_paths())
    assert {f"/{RECALL}/bars/{m}" for m in METHODS} <= entities
    assert {f"/{MAP}/database", f"/{MAP}/query", f"/{MAP}/matches", f"/{INFO}"} <= entities
    # each query of the shown trial: its first 3 matches in the whole database, by rank
    labels = column(out, f"/{MAP}/match_points", "Points2D:labels", static=False)
    detail_rows = whole_database_view(run, _shown(run)).matches.query_rows
    assert len(labels) == detail_rows.size and all(lab == ["#1", "#2", "#3"] for lab in labels)
    texts = column(out, f"/{INFO}", "TextDocument:text", static=False)
    want = whole_database_matches(
        run.database.descriptors, run.queries.descriptors, run.results.config, "brs", detail_rows, 3
    )
    for (text,), top in zip(texts, want.top_rows, strict=True):
        assert f"| 1 | {int(top[0])} |" in text and "Whole database (VPR protocol)" in text


def test_a_run_without_it_has_no_such_view(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    config = ProtocolConfig(trials=1, classes=4, prototypes=4, methods=("brs",), top_k=2)
    plain = localize(converted_sample.database, converted_sample.queries, config, workers=1)
    assert plain.whole_database is None
    out = run_record(plain, RecordOptions(rrd=tmp_path / "p.rrd", trial=0, method="brs"), pr_curves={})
    assert out is not None
    assert not [e for e in RrdReader(out).store().schema().entity_paths() if e.startswith("/whole_database")]


def _shown(run: LocalizeRun):  # type: ignore[no-untyped-def]
    from relattr_viz.localization import explain_trial

    return explain_trial(run.database.descriptors, run.queries.descriptors, run.results.config, 0, "brs")


def test_matches_of_the_view_are_within_the_ranked_frames(run: LocalizeRun) -> None:
    view = whole_database_view(run, _shown(run))
    assert view.matches.top_rows.shape[1] == 3
    assert np.all(np.diff(view.matches.top_distances, axis=1) >= 0)
