"""Trials: which cells and which prototype images each one uses, drawn from the seed.

Prototypes when ``prototypes != classes``: prototype slot ``i`` belongs to sampled cell
``i mod classes`` (round-robin), and each cell's prototypes are drawn from its database images
without replacement. With fewer prototypes than classes the last cells get none; a cell that
lacks enough distinct database images raises :class:`ConfigError`.

Randomness: one ``numpy.random.Generator(seed)`` draws, trial after trial, the cells
(``choice`` without replacement) and then, cell by cell in sampled order, its prototypes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, option_flag
from relattr_viz.localization.config import ProtocolConfig
from relattr_viz.localization.inputs import DescriptorSet

__all__ = ["TrialSample", "eligible_cells", "sample_trials"]


@dataclass(frozen=True)
class TrialSample:
    """One trial's sampled cells and prototype indices (rows of the database set)."""

    index: int
    cells: tuple[int, ...]
    prototypes: tuple[int, ...]


def eligible_cells(database: DescriptorSet, queries: DescriptorSet) -> npt.NDArray[np.int64]:
    """The cells that hold at least one database and one query image."""
    dc = np.asarray(database.classes, dtype=np.int64)
    qc = np.asarray(queries.classes, dtype=np.int64)
    return np.intersect1d(np.unique(dc[dc >= 0]), np.unique(qc[qc >= 0])).astype(np.int64)


def _too_few_cells(database: DescriptorSet, queries: DescriptorSet, eligible: int, classes: int) -> str:
    """Why too few cells hold both sessions' images, with the case that says what to do."""
    dc = np.asarray(database.classes)
    qc = np.asarray(queries.classes)
    base = (
        f"only {eligible} cells hold both database and query images; {option_flag('classes')} {classes} "
        "needs that many"
    )
    if qc.size and not (qc >= 0).any():
        return (
            f"every one of the {qc.size} query images lies outside the place grid, so no cell holds "
            "both sessions' images: convert the queries with the database's grid "
            f"(convert {option_flag('grid_from')} DATABASE.mcap)"
        )
    if dc.size and not (dc >= 0).any():
        return f"every one of the {dc.size} database images lies outside the place grid; {base}"
    return base


def sample_trials(
    database: DescriptorSet, queries: DescriptorSet, config: ProtocolConfig, count: int | None = None
) -> list[TrialSample]:
    """The first ``count`` (default ``config.trials``) trials drawn from ``config.seed``.

    Raises :class:`ConfigError` when fewer than ``config.classes`` cells hold both database and
    query images, or a sampled cell lacks distinct database images for its prototypes.
    """
    eligible = eligible_cells(database, queries)
    if eligible.size < config.classes:
        raise ConfigError(_too_few_cells(database, queries, eligible.size, config.classes))
    dc = np.asarray(database.classes, dtype=np.int64)
    order = np.argsort(dc, kind="stable")
    sorted_c = dc[order]
    rng = np.random.default_rng(config.seed)
    total = config.trials if count is None else count
    out: list[TrialSample] = []
    for t in range(total):
        cells = rng.choice(eligible, size=config.classes, replace=False)
        slots: list[int] = [0] * config.prototypes
        for ci, cell in enumerate(cells):
            mine = list(range(ci, config.prototypes, config.classes))
            if not mine:
                continue
            lo, hi = np.searchsorted(sorted_c, [cell, cell + 1])
            members = order[lo:hi]
            if members.size < len(mine):
                raise ConfigError(
                    f"cell {int(cell)} holds {members.size} database images, "
                    f"too few for {len(mine)} distinct prototypes"
                )
            picks = rng.choice(members, size=len(mine), replace=False)
            for slot, pick in zip(mine, picks, strict=True):
                slots[slot] = int(pick)
        out.append(TrialSample(index=t, cells=tuple(int(c) for c in cells), prototypes=tuple(slots)))
    return out
