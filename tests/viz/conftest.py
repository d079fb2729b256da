"""Fixtures of the recording tests: a small synthetic run to record."""

from __future__ import annotations

import numpy as np
import pytest

from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import (
    LocalizationResults,
    MethodTrialMetrics,
    ProtocolConfig,
    QueryDetail,
    TrialDetail,
    TrialResult,
    TrialSample,
)
from tests.helpers.recording import K, Run, synthetic_session


@pytest.fixture
def run() -> Run:
    """A 10 x 10 grid, 4 cells with 5 database and 3 query images each, 2 trials of brs + chance."""
    grid = PlaceGrid()
    cells = (12, 13, 57, 88)
    db = synthetic_session("db (database)", cells, 5, grid, "db")
    q = synthetic_session("q (queries)", cells, 3, grid, "q")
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
