"""The whole-database curves figure: both files, the same bytes twice, one line per method."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

from relattr_viz.viz.curves_plot import _ys, write_curves_figure

CURVES = {
    "recall_n": list(range(1, 101)),
    "recall_levels": [i / 100 for i in range(101)],
    "methods": {
        "brs": {
            "recall_at_n": [min(1.0, 0.1 + n / 120) for n in range(1, 101)],
            "precision": [1.0] * 41 + [0.0] * 60,
        },
        "nn-feature": {
            "recall_at_n": [min(1.0, 0.4 + n / 150) for n in range(1, 101)],
            "precision": [0.9] * 101,
        },
        "chance": {"recall_at_n": [n / 100 for n in range(1, 101)], "precision": [None] * 101},
    },
}


def test_the_figure_is_written_whole_and_reproducibly(tmp_path: Path) -> None:
    first = write_curves_figure(tmp_path / "a", CURVES, "db vs q")
    assert [p.suffix for p in first] == [".png", ".svg"]
    assert first[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = write_curves_figure(tmp_path / "b", CURVES, "db vs q")
    assert again[1].read_bytes() == first[1].read_bytes()  # no date in the SVG
    assert not list(tmp_path.glob(".*partial*"))


def test_a_pr_curve_stops_at_its_largest_recall_and_nan_is_a_gap() -> None:
    ys = _ys([1.0, 0.5, 0.0, 0.0], "precision")
    assert ys[:2] == [1.0, 0.5] and all(v != v for v in ys[2:])
    assert _ys([0.2, 0.0, 0.3], "recall_at_n") == [0.2, 0.0, 0.3]  # recalls are drawn as they are
    assert all(v != v for v in _ys([None, None], "precision"))
