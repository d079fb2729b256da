"""``relattr-viz frontier`` refuses an N it cannot draw in one line, before any scoring."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from relattr_viz.localization import frontier as frontier_sweep
from relattr_viz.runs import frontier as frontier_run
from tests.helpers.cli import cli, sole_error_line
from tests.helpers.code_sets import make_set


def test_an_undrawable_prototype_range_is_one_line_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    db, q = make_set(150, 8, 1), make_set(100, 8, 2)
    classes = np.asarray(db.classes).copy()
    classes[np.flatnonzero(classes == 3)[1:]] = 0  # cell 3 keeps one database image
    db = replace(db, classes=classes)
    model = SimpleNamespace(has_context=False, context_strengths=None, code_fits=None, part_bytes=dict)

    def sessions(*_a: object) -> tuple[object, object, object]:
        return SimpleNamespace(descriptors=db), SimpleNamespace(descriptors=q), model

    scored: list[str] = []

    def no_scoring(*_a: object, **_k: object) -> None:
        scored.append("run")
        raise AssertionError("scoring started before the draws were checked")

    monkeypatch.setattr(frontier_run, "open_pair", sessions)
    monkeypatch.setattr(frontier_sweep, "run_protocol", no_scoring)
    monkeypatch.setattr(frontier_sweep, "run_whole_database", no_scoring)
    paths = [tmp_path / "db.mcap", tmp_path / "q.mcap"]
    for p in paths:
        p.write_bytes(b"")
    out = tmp_path / "frontier"
    result = cli("frontier", *paths, "-o", out, "--classes", "4", "--trials", "30", "--prototypes", "4",
                 "--prototype-range", "2-15", "--code-bytes", "1", "--no-osr")  # fmt: skip
    line = sole_error_line(result, "--prototype-range 2-15", "--classes 4", "N up to 4 always works")
    assert "cell 3" in line and "8 cells hold both sessions' images" in line
    assert not scored and not (out / "frontier.json").exists()
