"""The results table: 80 columns, title included; what ± and the chance column mean; --wide."""

from __future__ import annotations

import dataclasses
import io

import pytest
from rich.console import Console

from relattr_viz.cli.columns import METRIC_COLUMNS
from relattr_viz.cli.side_table import MARK, compact_bytes, side_table
from relattr_viz.cli.table import results_tables, table_notes
from relattr_viz.localization import ALL_METHODS, ProtocolConfig, twins
from relattr_viz.runs.localize import LocalizeRun
from relattr_viz.stages.localize import LocalizeRequest, run_localize

from ..conftest import ConvertedSample


@pytest.fixture(scope="module")
def run(converted_sample: ConvertedSample) -> LocalizeRun:
    config = ProtocolConfig(trials=3, classes=4, prototypes=8, methods=ALL_METHODS)  # the shipped N
    request = LocalizeRequest(converted_sample.database, converted_sample.queries, config, workers=1)
    return run_localize(request).run


def _rendered(run: LocalizeRun, width: int, wide: bool = False) -> list[str]:
    buf = io.StringIO()
    console = Console(file=buf, width=width, color_system=None)
    for table in results_tables(run, wide):
        console.print(table)
    return buf.getvalue().splitlines()


def _with_metrics(run: LocalizeRun, keys: list[str]) -> LocalizeRun:
    summary = {m: {**s, **{k: 0.5 + i for i, k in enumerate(keys)}} for m, s in run.results.summary.items()}
    return dataclasses.replace(run, results=dataclasses.replace(run.results, summary=summary))


def _names(lines: list[str]) -> list[str]:
    return [ln.split("│")[1].strip().removesuffix(MARK) for ln in lines if ln.count("│") > 2]


def _context_aware(run: LocalizeRun) -> LocalizeRun:
    return dataclasses.replace(run, results=dataclasses.replace(run.results, context_aware=True))


def test_the_table_fits_80_columns_with_every_method(run: LocalizeRun) -> None:
    for shown in (run, _context_aware(run)):  # with a context ranker every row is there
        lines = _rendered(shown, width=200)  # its natural width, not squeezed by the console
        assert max(len(ln) for ln in lines) <= 80, "\n".join(lines)
        assert "…" not in "\n".join(_rendered(shown, width=80))  # nothing cut at 80 columns
        assert all(len(n) <= 80 for n in table_notes(shown))
    assert _names(_rendered(_context_aware(run), width=200)) == list(ALL_METHODS)


def test_pointwise_rows_fold_into_their_twins_without_a_context_ranker(run: LocalizeRun) -> None:
    s = run.results.summary
    assert not run.results.context_aware  # the default model: the twins are one method
    for p, t in twins.POINTWISE_TWINS.items():
        assert s[p] == s[t], p  # so folding loses nothing
    names = _names(_rendered(run, width=200))
    assert names == [m for m in ALL_METHODS if m not in twins.POINTWISE_TWINS]
    assert len(names) == len(set(names))
    notes = table_notes(run)
    assert any("no context-aware ranker, so each pointwise method is its twin" in n for n in notes)
    assert "brs-pointwise = brs, rrs-pointwise = rrs, rrs-strength-pointwise = rrs-strength" in notes
    assert not any("pointwise" in n for n in table_notes(_context_aware(run)))
    wide = _rendered(_with_metrics(run, ["metric_recall_at_1"]), width=200, wide=True)
    assert "brs-pointwise" not in "\n".join(wide)


def test_a_pointwise_method_run_without_its_twin_is_shown_as_its_alias(run: LocalizeRun) -> None:
    config = dataclasses.replace(run.results.config, methods=("brs-pointwise", "rrs"))
    summary = {m: run.results.summary[m] for m in config.methods}
    alone = dataclasses.replace(run, results=dataclasses.replace(run.results, config=config, summary=summary))
    assert _names(_rendered(alone, width=200)) == ["brs-pointwise (= brs)", "rrs"]
    assert any("brs-pointwise = brs" in n for n in table_notes(alone))
    assert _names(_rendered(_context_aware(alone), width=200)) == ["brs-pointwise", "rrs"]


def test_the_table_says_what_plus_minus_and_chance_are(run: LocalizeRun) -> None:
    lines = _rendered(run, width=200)
    header = next(ln for ln in lines if "method" in ln)
    assert "mAP±std" in header and "chance" in header and "B/img" in header
    notes = table_notes(run)
    assert any("±" in n and "standard deviation over the trials" in n for n in notes)
    chance = next(ln for ln in lines if ln.count("│") > 2 and ln.split("│")[1].strip() == "chance")
    cells = [c.strip() for c in chance.split("│")[1:-1]]
    assert cells[4] == "-"  # no chance level beside chance's own mAP
    s = run.results.summary["chance"]
    assert cells[3] == f"{s['map_mean']:.3f}±{s['map_std']:.3f}"
    assert cells[5] == f"{s['recall_at_1']:.3f}"
    brs = next(ln for ln in lines if ln.count("│") > 2 and ln.split("│")[1].strip() == "brs")
    assert brs.split("│")[5].strip() == f"{run.results.summary['brs']['chance_mean']:.3f}"


def test_wide_shows_the_metric_columns_only_when_the_summary_has_them(run: LocalizeRun) -> None:
    whole = 1 if run.whole_database is not None else 0  # the whole-database table comes last
    assert len(results_tables(run, wide=True)) == whole + (
        2 if any(c[0] in s for c in METRIC_COLUMNS for s in run.results.summary.values()) else 1
    )
    plain = _with_metrics(dataclasses.replace(run, whole_database=None), [])
    plain = dataclasses.replace(
        plain,
        results=dataclasses.replace(
            plain.results,
            summary={
                m: {k: v for k, v in s.items() if k not in dict((c[0], c) for c in METRIC_COLUMNS)}
                for m, s in plain.results.summary.items()
            },
        ),
    )
    assert len(results_tables(plain, wide=True)) == 1
    keys = ["metric_recall_at_1", "error_median_m", "auc_pr"]
    with_metrics = _with_metrics(plain, keys)
    assert len(results_tables(with_metrics, wide=False)) == 1
    text = "\n".join(_rendered(with_metrics, width=200, wide=True))
    words = " ".join(w for w in text.split() if w not in "│┃")  # a title wraps to its table's width
    assert f"within {run.results.config.positive_radius:g} m" in words
    assert "R@1" in text and "med m" in text and "AUC-PR" in text
    assert "R@20" not in text  # absent from the summary, so not shown
    assert "0.500" in text and "1.5" in text and "2.500" in text


def test_the_wide_table_fits_80_columns_too(run: LocalizeRun) -> None:
    keys = [c[0] for c in METRIC_COLUMNS]
    full = _with_metrics(run, keys)
    summary = {
        m: {**s, **{k: 1234.5 if k.startswith("error") else 0.123 for k in keys}}
        for m, s in full.results.summary.items()
    }
    full = dataclasses.replace(full, results=dataclasses.replace(full.results, summary=summary))
    lines = _rendered(full, width=200, wide=True)
    assert max(len(ln) for ln in lines) <= 80, "\n".join(lines)
    text = "\n".join(_rendered(full, width=80, wide=True))
    assert "…" not in text and "1234.5" in text and "R@100%P" in text


def test_the_whole_database_table_follows_with_its_draws_and_left_out_queries(run: LocalizeRun) -> None:
    from relattr_viz.cli.wholedb_table import whole_database_table

    whole = run.whole_database
    assert whole is not None  # on by default in the stage, as in the CLI
    lines = _rendered(run, width=200)
    at = next(i for i, ln in enumerate(lines) if ln.strip().startswith("whole database (VPR)"))
    assert at > max(i for i, ln in enumerate(lines) if "│" in ln)  # after the class table
    s = whole.summary["brs"]
    row = next(ln for ln in lines[at:] if ln.split() and ln.split()[0] == "brs")
    assert row.split()[1] == f"{s['mean']['metric_recall_at_1']:.3f}±{s['std']['metric_recall_at_1']:.3f}"
    assert row.split()[-1] == f"{s['mean']['recall_at_100_precision']:.3f}"
    nn = next(ln for ln in lines[at:] if ln.split() and ln.split()[0] == "nn-feature")
    r1 = whole.summary["nn-feature"]["mean"]["metric_recall_at_1"]
    assert nn.split()[1:3] == [f"{r1:.3f}", "exact"]  # nothing varies: no "± 0.000"
    notes = table_notes(run)
    assert any(f"{whole.n_left_out} left out" in n for n in notes)
    once = "\n".join(notes[next(i for i, n in enumerate(notes) if "scored once" in n) :])
    assert "nn-feature," in once or "nn-feature\n" in once or once.endswith("nn-feature")
    assert all(len(n) <= 80 for n in notes)
    # at its widest (errors of thousands of metres) it still fits 80 columns
    big = dataclasses.replace(
        whole,
        once={
            m: dataclasses.replace(v, error_median_m=1234.5, error_p90_m=9876.5)
            for m, v in whole.once.items()
        },
    )
    buf = io.StringIO()
    Console(file=buf, width=200, color_system=None).print(whole_database_table(big))
    assert max(len(ln) for ln in buf.getvalue().splitlines()) <= 80, buf.getvalue()


def test_every_row_gives_its_bytes_per_image_with_side_information(run: LocalizeRun) -> None:
    side = run.side_information
    lines = _rendered(run, width=200)
    rows = {
        ln.split("│")[1].strip(): [c.strip() for c in ln.split("│")[2:-1]]
        for ln in lines
        if ln.count("│") > 2
    }
    for name, cells in rows.items():
        method = name.removesuffix(MARK)
        assert cells[1] == compact_bytes(side[method]["bytes_per_image"]), name
        assert name.endswith(MARK) == bool(side[method]["flag"]), name  # the marker is the flag
    # the sample's maps are smaller than a 27-byte PQ codebook: flagged, and its osr twin is not
    assert side["pq-rrs-map"]["flag"] and not side["pq-rrs-osr"]["flag"]
    assert rows["nn-feature"][1] == compact_bytes(side["nn-feature"]["code_bytes"])  # no side information
    buf = io.StringIO()
    table = side_table(side, {m: m for m in side})
    assert table is not None
    Console(file=buf, width=200, color_system=None).print(table)
    text = buf.getvalue().splitlines()
    assert max(len(ln) for ln in text) <= 80, "\n".join(text)
    assert not any(ln.split() and ln.split()[0] in ("nn-feature", "chance") for ln in text)  # none held
    notes = table_notes(run)
    assert any(n.startswith("B/img") for n in notes) and any(n.startswith("†") for n in notes)


def test_compact_bytes_stays_within_five_characters() -> None:
    assert [compact_bytes(v) for v in (0, 27, 2806.4, 25_024.0, 336_384, 6_149_848, 13_484_032)] == [
        "0",
        "27",
        "2,806",
        "25.0K",
        "336K",
        "6.1M",
        "13.5M",
    ]


def test_the_reading_rests_on_disjoint_fits_only(run: LocalizeRun) -> None:
    notes = table_notes(run)
    s = run.results.summary
    for paper in ("brs", "rrs"):
        nbytes = int(s[paper]["bytes_per_descriptor"])
        at = next(i for i, n in enumerate(notes) if n.startswith(f"reading at {nbytes} B"))
        osr = [f"{scheme}-{paper}-osr" for scheme in ("pca-sign", "itq", "pq")]
        best = max(osr, key=lambda m: s[m]["map_mean"])
        line = notes[at + 1]
        assert f"{paper} {s[paper]['map_mean']:.3f} vs {best} {s[best]['map_mean']:.3f} (best of 3)" in line
        pair = next(c for c in run.paired if (c.first, c.second, c.metric) == (paper, best, "map"))
        assert line.endswith(f": {pair.verdict}") and len(line) <= 80
    # the paired notes give no verdict against a map fit
    paired = [n for n in notes if n.startswith("  brs - ") or n.startswith("  rrs - ")]
    assert paired and all(n.endswith("(map fit)") == ("-map " in n) for n in paired)
    # were every code transductive, there would be no verdict at all
    only_map = {m: {**v, "transductive": True} for m, v in run.side_information.items()}
    notes = table_notes(dataclasses.replace(run, side_information=only_map))
    assert "  no code of 3 B fit on disjoint data ran: no verdict" in notes
    assert all(len(n) <= 80 for n in notes)
