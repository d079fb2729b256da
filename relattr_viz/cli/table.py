"""The results table of a localize run, and the notes printed under it.

The table fits 80 columns (title included) for NCLT's session names. ``±`` is the sample
standard deviation over the trials; the chance column is the mAP a random ranking is expected to
score on the same trials. The metric-space table (``wide``, also within 80 columns) is shown where
the summary has its keys.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from relattr_viz.cli.columns import METRIC_COLUMNS
from relattr_viz.cli.reading import reading_notes
from relattr_viz.cli.report import say
from relattr_viz.cli.side_table import compact_bytes, marked, side_notes, side_table
from relattr_viz.cli.wholedb_table import NOT_METRES, whole_database_notes, whole_database_table
from relattr_viz.localization import twins
from relattr_viz.positive_kinds import describe_positives, metric_positions

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from relattr_viz.localization.paired import PairedComparison
    from relattr_viz.runs.localize import LocalizeRun

__all__ = ["paired_notes", "print_results", "results_tables", "table_notes"]

_NO_VALUE = "-"


def _rows(run: LocalizeRun) -> list[tuple[str, dict[str, float]]]:
    """The summary's rows, one per distinct method (folded ``-pointwise`` twins left out)."""
    res = run.results
    gone = twins.folded(res.config.methods, res.context_aware)
    return [(m, s) for m, s in res.summary.items() if m not in gone]


def _rows_named(run: LocalizeRun) -> dict[str, str]:
    return {m: _label(run, m) for m, _s in _rows(run)}


def _label(run: LocalizeRun, method: str) -> str:
    return twins.label(method, run.results.config.methods, run.results.context_aware)


def _class_table(run: LocalizeRun) -> Table:
    from rich.table import Table

    title = f"{run.database.session} (database) vs {run.queries.session} (queries)"
    rows = _rows(run)
    longest = max((len(_label(run, m)) for m, _s in rows), default=0)
    table = Table(title=title, pad_edge=longest <= 18)  # within 80 columns for the longest names
    for col in ("method", "bytes", "B/img", "mAP±std", "chance", "R@1", "R@5"):
        table.add_column(col, justify="left" if col == "method" else "right", no_wrap=True)
    side = run.side_information
    for name, s in rows:
        is_chance = name == "chance"  # its mAP is the chance level itself
        table.add_row(
            marked(_label(run, name), side.get(name)),
            f"{int(s['bytes_per_descriptor'])}",
            compact_bytes(side[name]["bytes_per_image"]) if name in side else _NO_VALUE,
            f"{s['map_mean']:.3f}±{s['map_std']:.3f}",
            _NO_VALUE if is_chance else f"{s['chance_mean']:.3f}",
            f"{s['recall_at_1']:.3f}",
            f"{s['recall_at_5']:.3f}",
        )
    return table


def _metric_table(run: LocalizeRun) -> Table | None:
    from rich.table import Table

    rows = _rows(run)
    columns = [c for c in METRIC_COLUMNS if any(c[0] in s for _m, s in rows)]
    if not columns:
        return None
    radius = run.results.config.positive_radius
    metres = metric_positions(run.database.positives)
    what = (
        f"a match lies within {radius:g} m" if metres else describe_positives(run.database.positives, radius)
    )
    errors = "the top match's error" if metres else f"{NOT_METRES} (made-up positions)"
    table = Table(
        title=f"metric space: {what}; med, p90: {errors}",
        box=None,
        padding=(0, 0, 0, 1),  # one space between columns, so that it fits 80 columns as well
        pad_edge=False,
    )
    table.add_column("method", justify="left", no_wrap=True)
    for _key, header, _fmt in columns:
        table.add_column(header, justify="right", no_wrap=True)
    for name, s in rows:
        cells = [
            _NO_VALUE
            if key not in s
            else NOT_METRES
            if not metres and key.endswith("_m")
            else fmt.format(s[key])
            for key, _header, fmt in columns
        ]
        table.add_row(_label(run, name), *cells)
    return table


def results_tables(run: LocalizeRun, wide: bool = False) -> list[Table]:
    """The class-protocol table, with ``wide`` the metric-space one where the run has it, then
    the whole-database (VPR) protocol's where it was run."""
    tables = [_class_table(run)]
    metric = _metric_table(run) if wide else None
    if metric is not None:
        tables.append(metric)
    if run.whole_database is not None:
        res = run.results
        gone = twins.folded(res.config.methods, res.context_aware)
        labels: dict[str, str | None] = {
            m: None if m in gone else marked(_label(run, m), run.side_information.get(m))
            for m in res.config.methods
        }
        tables.append(whole_database_table(run.whole_database, labels))
    return tables


def table_notes(run: LocalizeRun) -> list[str]:
    """The lines under the table: the protocol, what the columns mean, the model, what was dropped."""
    res = run.results
    cfg = res.config
    notes = [
        f"{cfg.trials} trials of {cfg.classes} place classes, N = {cfg.prototypes} prototypes, "
        f"seed {cfg.seed}",
        "± : the standard deviation over the trials",
        "chance: the mAP a random ranking is expected to score on the same trials",
    ]
    notes += side_notes(run.side_information)
    notes += reading_notes(run)
    if "chance" in res.summary:
        notes.append("chance row: the expected mAP and R@K of a random ranking")
    notes.append(f"model: {run.model.name} (context-aware ranker: {'yes' if res.context_aware else 'no'})")
    notes += twins.fold_note(cfg.methods, res.context_aware)
    for m, why in res.left_out.items():
        notes += [f"default method left out: {m}:", f"  {why}"]
    if res.dropped_database or res.dropped_queries:
        notes.append(
            f"dropped outside the grid: {res.dropped_database} database, {res.dropped_queries} query images"
        )
    if run.whole_database is not None:
        notes += whole_database_notes(run.whole_database, twins.folded(cfg.methods, res.context_aware))
    return notes + paired_notes(run)


def _paired_block(pairs: list[PairedComparison], head: str, unit: str) -> list[str]:
    if not pairs:
        return []
    lines = [
        f"paired, {head} over {pairs[0].n} {unit}: first - second,",
        f"  [95 % bootstrap interval], share of {unit} won by first, verdict (none",
        "  against a map fit: fit on the evaluated database, a reference):",
    ]
    width = max(len(c.first) + len(c.second) for c in pairs) + 3
    for c in pairs:
        lo, hi = c.ci95
        name = f"{c.first} - {c.second}".ljust(width)
        verdict = "higher" if lo > 0 else "lower" if hi < 0 else "within noise"
        if c.reference:
            verdict = "(map fit)"  # transductive: an upper reference, never a verdict
        lines.append(f"  {name} {c.mean_difference:+.3f} [{lo:+.3f}, {hi:+.3f}] won {c.won:4.0%} {verdict}")
    return lines


def paired_notes(run: LocalizeRun) -> list[str]:
    """The paper's methods against the codes at their sizes and against chance, paired on mAP over
    the trials and (where it ran) on whole-database R@1 over the queries: the mean difference,
    its 95 % bootstrap interval, the share of units the first method won, and which is larger (or
    noise). The codes against chance are in the results file."""
    paper = ("brs", "rrs")
    trials = [c for c in run.paired if c.metric == "map" and c.first in paper]
    whole = [c for c in run.whole_paired if c.first in paper]
    return _paired_block(trials, "mAP", "trials") + _paired_block(whole, "whole-database R@1", "queries")


def print_results(run: LocalizeRun, wide: bool = False, console: Console | None = None) -> None:
    """Print the table(s) and the notes under them."""
    from rich.console import Console

    console = console or Console()
    for table in results_tables(run, wide):
        console.print(table)
    side = side_table(run.side_information, _rows_named(run))
    if side is not None:
        console.print(side)
    for note in table_notes(run):
        say(note)
