"""Why the query's top match won: the query's rank column beside the top match's and the first
correct match's, and each attribute's share of the BRS (or RRS) distance, as a markdown table.

BRS is ``sum_j |R[j,1] - R'[j,1]|`` (the rank of the image itself among the prototypes, per
attribute); RRS sums the same over every column. A row's share is its term of that sum, so the
shares add up to the distance; a bar of blocks shows each share beside its number.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz.localization import Kind
from relattr_viz.localization.why import attribute_shares
from relattr_viz.viz.columns import metres
from relattr_viz.viz.rankmatrix import row_labels

__all__ = ["Side", "why_markdown"]

#: blocks of the longest bar
BAR_BLOCKS = 8


@dataclass(frozen=True)
class Side:
    """One match the query is compared with: its rank (1-based) in the shown method's list, its
    class label, metres from the query, whether it is correct, and its rank matrix."""

    rank: int
    cls: str
    metres: float
    correct: bool
    ranks: npt.NDArray[np.uint8]


def _bar(value: int, top: int) -> str:
    n = 0 if top <= 0 or value <= 0 else max(1, round(BAR_BLOCKS * value / top))
    return f"{value} {'█' * n}".rstrip()


def why_markdown(
    query_ranks: npt.ArrayLike,
    matches: Sequence[Side],
    kind: Kind,
    names: Sequence[str] = (),
    note: str = "",
) -> str:
    """The table: one row per attribute (``names``), the query's own rank, then for each of
    ``matches`` (the top match, then the first correct one) its rank and its share of ``kind``'s
    distance; a last row with each distance, and a line with their classes and metres. ``note``
    ends the heading (say when the shown method ranks by another distance)."""
    q = np.asarray(query_ranks, dtype=np.int64)
    m = q.shape[0]
    shares = [attribute_shares(q, s.ranks, kind) for s in matches]
    top = max((int(x.max()) for x in shares if x.size), default=0)
    what = "own-rank difference (column q)" if kind is Kind.BRS else "sum of its row's rank differences"
    lines = [f"**Why #1 won** · {kind.value.upper()} share = {what}{note}"]
    head = ["attribute", "q"]
    for s in matches:
        tag = f"#{s.rank} {'✓' if s.correct else '✗'}"
        head += [tag, "share"]
    lines += ["", "| " + " | ".join(head) + " |", "|---|---:" + "|---:|---" * len(matches) + "|"]
    for j, name in enumerate(row_labels(names, m)):
        cells = [name, str(int(q[j, 0]))]
        for s, sh in zip(matches, shares, strict=True):
            cells += [str(int(s.ranks[j, 0])), _bar(int(sh[j]), top)]
        lines.append("| " + " | ".join(cells) + " |")
    total = [f"**{kind.value.upper()} distance**", ""]
    for sh in shares:
        total += ["", f"**{int(sh.sum())}**"]
    lines.append("| " + " | ".join(total) + " |")
    where = [
        f"#{s.rank} {'correct' if s.correct else 'wrong'}: {s.cls}, {metres(s.metres)} from the query"
        for s in matches
    ]
    lines += ["", " · ".join(where)]
    return "\n".join(lines)
