"""The whole-database (VPR) protocol's table and its notes, printed after the class-protocol table.

Within 80 columns: R@1 carries its std over prototype draws (``mean±std``); the other columns are
means over draws. Methods that do not depend on prototypes are scored once: ``exact`` where
nothing varies (nn-feature, chance), ``1 fit`` for a code (one seeded fit).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from relattr_viz.cli.columns import METRIC_COLUMNS
from relattr_viz.localization.methods import Kind, method_spec
from relattr_viz.positive_kinds import describe_positives

if TYPE_CHECKING:
    from rich.table import Table

    from relattr_viz.localization.wholedb import WholeDatabaseResults

__all__ = ["WHOLE_DATABASE_COLUMNS", "whole_database_notes", "whole_database_table"]

#: summary keys after R@1, with their headers and formats: the metric columns of the class
#: protocol's table, R@1 apart (it carries its std over draws here)
WHOLE_DATABASE_COLUMNS: tuple[tuple[str, str, str], ...] = METRIC_COLUMNS[1:]


#: what a column in metres shows where positions are made up (place or list positives)
NOT_METRES = "n/a"


def _fmt(fmt: str, value: float, metric: bool = True) -> str:
    if not metric and fmt == "{:.1f}":  # metres of made-up positions
        return NOT_METRES
    if value != value:  # NaN: not defined
        return "-"
    if fmt == "{:.1f}" and abs(value) >= 1000:  # metres: at most 5 characters up to 99999 m
        return f"{value:.0f}"
    return fmt.format(value)


def _r1_cell(method: str, s: Mapping[str, Any]) -> str:
    """R@1 with what varies: ``±`` its std over prototype draws; ``exact`` where nothing does (the
    full feature, chance in closed form); ``1 fit`` for a code scored on its one seeded fit (its
    spread over fit seeds is not measured)."""
    r1 = s["mean"]["metric_recall_at_1"]
    if r1 != r1:
        return "-"
    if s["per_draw"]:
        return f"{r1:.3f}±{s['std']['metric_recall_at_1']:.3f}"
    kind = method_spec(method).kind
    return f"{r1:.3f} {'1 fit' if kind is Kind.CODE else 'exact'}"


def whole_database_table(
    whole: WholeDatabaseResults, labels: Mapping[str, str | None] | None = None
) -> Table:
    """One row per method: R@1 ± std over draws, then the means of the other figures. ``labels``
    names a method's row (None: the row is left out, as a folded ``-pointwise`` twin is)."""
    from rich.table import Table

    what = describe_positives(whole.positives, whole.config.positive_radius)
    table = Table(
        title=f"whole database (VPR): each query ranks all {whole.n_database} frames; {what}",
        box=None,
        padding=(0, 0, 0, 1),
        pad_edge=False,
    )
    table.add_column("method", justify="left", no_wrap=True)
    table.add_column("R@1 ± std", justify="right", no_wrap=True)
    for _key, header, _fmt_s in WHOLE_DATABASE_COLUMNS:
        table.add_column(header, justify="right", no_wrap=True)
    labels = labels or {}
    for name, s in whole.summary.items():
        label = labels.get(name, name)
        if label is None:
            continue
        mean = s["mean"]
        cells = (_fmt(fmt, mean[key], whole.metric) for key, _h, fmt in WHOLE_DATABASE_COLUMNS)
        table.add_row(label, _r1_cell(name, s), *cells)
    return table


def whole_database_notes(whole: WholeDatabaseResults, folded: Mapping[str, str] | None = None) -> list[str]:
    """The lines under the whole-database table: draws, who is scored once, what was left out
    (``folded`` methods are not named: they are their twins)."""
    cfg = whole.config
    summary = whole.summary
    once = [m for m, s in summary.items() if not s["per_draw"] and m not in (folded or {})]
    notes = [
        f"whole database: {whole.draws} draws of N = {cfg.prototypes} prototypes from all its frames "
        f"(seed {cfg.seed})",
        "whole database ± : the standard deviation of R@1 over the draws",
        "whole database R@1 exact: nothing varies; 1 fit: a code's one seeded fit",
    ]
    line = "whole database, scored once (no prototypes):"
    for i, m in enumerate(once):  # as many lines of at most 80 columns as the names need
        word = f" {m}" + ("," if i < len(once) - 1 else "")
        if len(line) + len(word) > 80:
            notes.append(line)
            line = " "
        line += word
    if once:
        notes.append(line)
    none = f"none within {cfg.positive_radius:g} m" if whole.metric else "no positive"
    notes.append(
        f"whole database: {whole.n_kept} of {whole.n_queries} queries scored, {whole.n_left_out} left "
        f"out ({none})"
    )
    if not whole.metric:
        notes.append(f"whole database: the positions are made up, so med m and p90 m are {NOT_METRES}")
    db_none, q_none = whole.no_position
    if db_none or q_none:
        notes.append(
            f"whole database: without a position, left out: {db_none} database, {q_none} query frames"
        )
    return notes
