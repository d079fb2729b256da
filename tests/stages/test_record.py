"""record.py directly: a tiny localize run of the built-in sample recorded to an .rrd and read back.

What is checked is what a user reads off the recording: every ranked method's top match on every
query with the rank of its first correct match, the queries table sorted by AP, the rank
matrix's rows named by the model, labels on the trial's cells only, and the PR-curve hook.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from relattr_viz.errors import ConfigError
from relattr_viz.localization import ProtocolConfig, QueryDetail, TrialDetail, explain_trial
from relattr_viz.runs.localize import LocalizeRun, localize
from relattr_viz.stages.record import RecordOptions, run_record
from relattr_viz.viz.charts import log_pr_curves
from relattr_viz.viz.compare import Explanation, MethodPick
from relattr_viz.viz.explain import explain_run, run_pr_curves
from relattr_viz.viz.rankmatrix import matrix_image, rank_colors
from tests.conftest import ConvertedSample
from tests.helpers.recording import chunks, column

METHODS = ("brs", "rrs", "nn-feature", "chance")
TRIAL = 1


@pytest.fixture(scope="module")
def small_run(converted_sample: ConvertedSample) -> LocalizeRun:
    config = ProtocolConfig(trials=2, classes=4, prototypes=4, methods=METHODS, top_k=3)
    return localize(converted_sample.database, converted_sample.queries, config, workers=1)


def _first_correct(detail: TrialDetail) -> list[int]:
    """Brute force: 1 + the position of the first correct match in the whole ranking."""
    return [int(np.flatnonzero(q.top_correct)[0]) + 1 for q in detail.queries]


def test_run_record_shows_every_method_and_why(small_run: LocalizeRun, tmp_path: Path, strict: None) -> None:
    run = small_run
    curves = {"brs": (np.array([0.0, 0.5, 1.0]), np.array([1.0, 0.8, 0.4]))}
    out = run_record(run, RecordOptions(rrd=tmp_path / "r.rrd", trial=TRIAL, method="rrs"), pr_curves=curves)
    assert out is not None and out.exists()
    entities = set(RrdReader(out).store().schema().entity_paths())
    ranked = [m for m in METHODS if m != "chance"]
    assert {f"/methods/{m}/image" for m in ranked} <= entities
    assert "/methods/chance/image" not in entities
    assert "/pr_curve/brs" in entities and "/matches/first_correct/image" in entities

    db, q = run.database.descriptors, run.queries.descriptors
    n_db = run.results.trials[TRIAL].n_database
    for m in ranked:
        full = explain_trial(db, q, run.results.config, TRIAL, m, k=n_db)
        labels = column(out, f"/methods/{m}/frame", "Points2D:labels", static=False)
        assert len(labels) == len(full.queries)  # one thumbnail per query
        for (label,), qd, rank in zip(labels, full.queries, _first_correct(full), strict=True):
            assert label.startswith(f"{m}\n")
            if qd.top_correct[0]:
                assert "top match correct" in label
            else:
                assert f"1st correct #{rank}" in label

    # the queries table: worst AP first, every query once, with its timeline value
    ((text,),) = column(out, "/queries_by_ap", "TextDocument:text", static=True)
    rows = [r.split("|") for r in text.splitlines() if r.startswith("| 0.") or r.startswith("| 1.")]
    aps = [float(r[1]) for r in rows]
    positions = [int(r[2].strip(" *")) for r in rows]
    shown = explain_trial(db, q, run.results.config, TRIAL, "rrs")
    assert aps == sorted(aps) and sorted(positions) == list(range(len(shown.queries)))
    for ap, pos in zip(aps, positions, strict=True):
        assert ap == pytest.approx(shown.queries[pos].average_precision, abs=5e-4)

    # the rank matrix's rows carry the model's attribute names
    (names,) = column(out, "/rank_matrix/rows", "Points2D:labels", static=True)
    assert names[: len(run.model.attribute_names)] == list(run.model.attribute_names)

    # labels on the trial's cells only; the grid's 100 cells have none
    (grid_chunk,) = chunks(out, "/map/grid")
    assert "Boxes2D:labels" not in grid_chunk.to_record_batch().schema.names
    (legend,) = column(out, "/map/trial_cells/labels", "Points2D:labels", static=True)
    cells = run.results.trials[TRIAL].cells
    assert [entry.split(" · ")[0] for entry in legend] == [run.database.grid.label(c) for c in cells]

    # descriptor distances never read as metres; metres are said as such
    match_labels = column(out, "/matches/rank_1/frame", "Points2D:labels", static=False)
    assert all("descr. dist." in lab and "d=" not in lab for (lab,) in match_labels)
    shown_k = explain_trial(db, q, run.results.config, TRIAL, "rrs", k=1)
    for (lab,), qd in zip(match_labels, shown_k.queries, strict=True):
        row, qrow = int(qd.top_indices[0]), qd.query_index
        metres = np.hypot(db.x[row] - q.x[qrow], db.y[row] - q.y[qrow])
        said = float(lab.rsplit("\n", 1)[1].removesuffix(" m away"))
        assert said == pytest.approx(metres, abs=0.51 if metres >= 9.95 else 0.051), lab


def test_the_summary_gives_each_methods_bytes_per_image(small_run: LocalizeRun, tmp_path: Path) -> None:
    """The recording's results table has the run's side information: bytes per image per method."""
    out = run_record(small_run, RecordOptions(rrd=tmp_path / "b.rrd", trial=0, method="brs"), pr_curves={})
    assert out is not None
    ((text,),) = column(out, "/summary", "TextDocument:text", static=True)
    lines = text.splitlines()
    start = next(i for i, r in enumerate(lines) if r.startswith("| method | bytes/descr."))
    cols = [c.strip() for c in lines[start].strip("|").split("|")]
    assert cols[:3] == ["method", "bytes/descr.", "B/img"]
    table = lines[start + 2 : lines.index("", start)]  # the method table's rows, up to its end
    rows = {r.split("|")[1].strip(" *◀"): r.split("|")[3].strip() for r in table}
    side = small_run.side_information
    for m in METHODS:
        key = next(k for k in rows if k.startswith(m) and k.removeprefix(m).strip() in ("", "†"))
        assert float(rows[key].replace(",", "")) == pytest.approx(side[m]["bytes_per_image"], abs=0.05), m
    assert side["brs"]["bytes_per_image"] > side["brs"]["code_bytes"]  # the prototypes and rankers count
    assert "†" not in text  # no code fit on the map in this run


def test_the_query_text_says_why_its_top_match_won(small_run: LocalizeRun, tmp_path: Path) -> None:
    """Each query's text: its rank column beside the top match's (and the first correct one's),
    and each attribute's share of the RRS distance, which add up to the distance ranked by."""
    out = run_record(
        small_run, RecordOptions(rrd=tmp_path / "w.rrd", trial=TRIAL, method="rrs"), pr_curves={}
    )
    assert out is not None
    db, q = small_run.database.descriptors, small_run.queries.descriptors
    shown = explain_trial(db, q, small_run.results.config, TRIAL, "rrs", k=1)
    texts = column(out, "/query/info", "TextDocument:text", static=False)
    names = list(small_run.model.attribute_names)
    assert len(texts) == len(shown.queries)
    for (text,), qd in zip(texts, shown.queries, strict=True):
        assert "**Why #1 won** · RRS share" in text
        rows = [ln.split("|")[1:-1] for ln in text.splitlines() if ln.startswith("| ")]
        header = [c.strip() for c in rows[0]]
        assert header[:3] == ["attribute", "q", f"#1 {'✓' if qd.top_correct[0] else '✗'}"]
        assert len(header) == (4 if qd.top_correct[0] else 6)  # a wrong top: the first correct beside it
        body = {r[0].strip(): r for r in rows[1:]}
        for j, name in enumerate(names):
            assert int(body[name][1]) == int(qd.rank_matrix[j, 0])  # the query's own rank column
        shares = [int(body[n][3].split()[0]) for n in names]
        total = int(body["**RRS distance**"][3].strip(" *"))
        assert sum(shares) == total == pytest.approx(float(qd.top_distances[0]))


def test_pointwise_twins_get_one_methods_view(small_run: LocalizeRun) -> None:
    from relattr_viz.viz.explain import explain, pr_curves

    db, q = small_run.database.descriptors, small_run.queries.descriptors
    methods = ("brs", "brs-pointwise", "rrs")
    config = ProtocolConfig(trials=2, classes=4, prototypes=4, methods=methods, top_k=3)
    _, shown = explain(db, q, config, TRIAL, "rrs")
    assert [p.method for p in shown.picks] == ["brs", "rrs"]  # brs-pointwise is brs: folded
    assert set(pr_curves(db, q, config, TRIAL)) == {"brs", "rrs"}  # and so is its PR curve
    _, as_alias = explain(db, q, config, TRIAL, "brs-pointwise")  # asked for by name: it stays
    assert [p.method for p in as_alias.picks] == ["brs-pointwise", "rrs"]
    alone = ProtocolConfig(trials=2, classes=4, prototypes=4, methods=("brs-pointwise", "rrs"), top_k=3)
    _, lone = explain(db, q, alone, TRIAL, "rrs")
    assert [p.method for p in lone.picks] == ["brs-pointwise", "rrs"]
    assert lone.label("brs-pointwise") == "brs-pointwise (= brs)" and lone.label("rrs") == "rrs"


def test_without_curves_there_is_no_pr_view(small_run: LocalizeRun, tmp_path: Path) -> None:
    out = run_record(small_run, RecordOptions(rrd=tmp_path / "r.rrd", trial=0, method="brs"), pr_curves={})
    assert out is not None
    assert not [e for e in RrdReader(out).store().schema().entity_paths() if e.startswith("/pr_curve")]


def test_default_pr_curves_are_the_trials_and_their_area_is_its_auc(small_run: LocalizeRun) -> None:
    curves = run_pr_curves(small_run, TRIAL)
    assert set(curves) == {m for m in METHODS if m != "chance"}
    for m, (recall, precision) in curves.items():
        assert recall[0] == 0.0 and precision[0] == 1.0 and np.all(np.diff(recall) >= 0)
        # the area under the expected curve is at most the expected AUC-PR of the results (the
        # two differ by the variance of tied top matches), and equal to it without ties: nn-feature
        area = float(np.sum(np.diff(recall) * (precision[1:] + precision[:-1]) / 2))
        metric = small_run.results.trials[TRIAL].metrics[m].metric
        assert metric is not None and area <= metric.auc_pr + 1e-9
        if m == "nn-feature":
            assert area == pytest.approx(metric.auc_pr)


def test_explain_run_keeps_top_k_for_the_shown_method(small_run: LocalizeRun) -> None:
    detail, explanation = explain_run(small_run, TRIAL, "nn-feature")
    assert {len(q.top_indices) for q in detail.queries} == {3}
    assert [p.method for p in explanation.picks] == ["brs", "rrs", "nn-feature"]
    pick = explanation.pick("nn-feature")
    assert pick is not None and np.all(pick.first_ranks >= 1)  # the whole ranking holds a correct one
    np.testing.assert_array_equal(pick.top_rows, [int(q.top_indices[0]) for q in detail.queries])
    with pytest.raises(ConfigError, match="trial 5 is not"):
        run_record(small_run, RecordOptions(trial=5, method="brs", spawn=True))


def _query(i: int, correct: list[bool]) -> QueryDetail:
    n = len(correct)
    return QueryDetail(
        query_index=i,
        query_class=0,
        top_indices=np.arange(10, 10 + n, dtype=np.int64),
        top_distances=np.arange(n, dtype=np.float64),
        top_correct=np.array(correct),
        average_precision=0.5,
        rank_matrix=np.ones((2, 3), dtype=np.uint8),
    )


def test_method_pick_from_a_detail() -> None:
    detail = TrialDetail(0, "brs", (0,), (0,), (_query(4, [False, False, True]), _query(7, [False, False])))
    pick = MethodPick.from_detail(detail)
    assert pick.first_ranks.tolist() == [3, 0] and pick.first_rows.tolist() == [12, -1]
    assert pick.label(0) == "brs\nwrong\n1st correct #3" and "none correct" in pick.label(1)
    named = pick.label(0, "brs-pointwise (= brs)", 1234.0)
    assert named == "brs-pointwise (= brs)\nwrong\n1st correct #3\n1234 m away"
    other = TrialDetail(0, "brs", (0,), (0,), (_query(5, [True]), _query(7, [True])))
    with pytest.raises(ConfigError, match="not of the shown trial's queries"):
        Explanation((pick,)).check(other)


def test_pr_curves_are_checked() -> None:
    rec = rr.RecordingStream("test-pr", recording_id="test-pr")
    with pytest.raises(ConfigError, match="one equal length") as err:
        log_pr_curves(rec, {"brs": (np.zeros(3), np.zeros(2))})
    assert err.value.option == "pr_curves"
    with pytest.raises(ConfigError, match=r"outside 0\.\.1"):
        log_pr_curves(rec, {"brs": (np.array([0.0, 2.0]), np.array([1.0, 0.5]))})


def test_rank_colours_and_legend() -> None:
    pal = rank_colors(9)
    assert pal.shape == (10, 4) and len({tuple(c) for c in pal[1:].tolist()}) == 9
    img = matrix_image(np.array([[1, 9], [9, 1]]))
    assert img.shape == (4, 2, 4)
    np.testing.assert_array_equal(img[0, 0], img[1, 1])
    assert img[2, :, 3].max() == 0  # the spacer row is transparent
    np.testing.assert_array_equal(img[3], rank_colors(2)[1:])
