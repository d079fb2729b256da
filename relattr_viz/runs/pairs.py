"""hloc's retrieval pairs from a localize run: each query's first K database frames in the whole
database, by one method (``localize --pairs-out FILE --pairs-method M --pairs-k K``).

The file is what hloc's ``pairs_from_retrieval`` writes and its ``parse_retrieval`` reads: one
``query_name db_name`` line per pair, the queries in session order, each query's matches best
first (ties broken by database row), names as each frame keeps them (its source file name). So
BRS, or any code of the run, can serve as hloc's retrieval stage. Every query of the session is
listed; the database is every frame with a position (what the whole-database protocol ranks); a
prototype method ranks on prototype draw 0, as ``--save-rankings`` does.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from relattr_viz.atomic import atomic_write
from relattr_viz.errors import ConfigError, DatasetError, option_flag
from relattr_viz.limits import MAX_TOP_K
from relattr_viz.localization.methods import check_ranked

if TYPE_CHECKING:
    from relattr_viz.runs.localize import LocalizeRun

__all__ = ["DEFAULT_PAIRS_K", "check_pairs", "pairs_lines", "write_pairs"]

#: matches per query in the pairs file (hloc's examples retrieve 5 to 50)
DEFAULT_PAIRS_K = 20


def check_pairs(method: str, k: int, methods: tuple[str, ...]) -> None:
    """Before any work: ``method`` ranks and is one of the run's ``methods``, ``k`` in 1..100."""
    check_ranked(method, "write as pairs")
    if method not in methods:
        raise ConfigError(
            f"{method} is not a method of this run; name it in {option_flag('methods')} too "
            f"(the run's: {', '.join(methods)})",
            option="pairs_method",
        )
    if not 1 <= k <= MAX_TOP_K:
        raise ConfigError(f"must be in 1..{MAX_TOP_K}, got {k}", option="pairs_k")


def _spaced(names: list[str], where: Path) -> None:
    bad = [n for n in names if not n or any(c.isspace() for c in n)]
    if bad:
        raise DatasetError(
            f"holds frame names with spaces or line breaks (first: {bad[0]!r}), which hloc's pairs "
            "format cannot hold",
            where,
        )


def pairs_lines(run: LocalizeRun, method: str, k: int) -> list[str]:
    """The pairs file's lines (module doc)."""
    from relattr_viz.localization.wholedb import whole_database_matches

    db, q = run.database, run.queries
    context = run.model.context_strengths if run.model.has_context else None
    rows = np.arange(len(q.descriptors), dtype=np.int64)
    got = whole_database_matches(
        db.descriptors,
        q.descriptors,
        run.results.config,
        method,
        rows,
        k,
        0,
        context,
        db.positives,
        run.results.codebook,
    )
    q_names = [q.name(int(r)) for r in got.query_rows]
    db_names = [db.name(r) for r in range(len(db.descriptors))]
    _spaced(q_names, q.path)
    _spaced(db_names, db.path)
    return [f"{qn} {db_names[int(r)]}" for qn, top in zip(q_names, got.top_rows, strict=True) for r in top]


def write_pairs(run: LocalizeRun, path: Path, method: str, k: int, force: bool = False) -> Path:
    """The pairs file at ``path``, written atomically; returns ``path``."""
    data = "".join(line + "\n" for line in pairs_lines(run, method, k)).encode()
    with atomic_write(Path(path), force=force) as fh:
        fh.write(data)
    return Path(path)
