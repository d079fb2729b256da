"""Session views (relattr_viz/viz/session.py): built from a loaded session, shapes checked."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from relattr_viz.errors import DatasetError
from relattr_viz.geo import NCLT_GEO
from relattr_viz.localization import (
    DescriptorSet,
)
from relattr_viz.viz.session import SessionView, session_view
from tests.helpers.recording import Run


def test_session_view_of_a_loaded_session(run: Run) -> None:
    v = run.database
    ds = DescriptorSet(v.utime, v.x_north, v.y_east, v.class_id, np.zeros((len(v), 2), np.float32))
    fixes = np.stack([np.linspace(42.0, 42.1, len(v)), np.full(len(v), -83.7)], axis=1)
    loaded = SimpleNamespace(
        session="2012-03-31",
        descriptors=ds,
        jpeg=v.jpeg,
        geo=NCLT_GEO,
        latlon=lambda: fixes,
        positives="place",
    )
    view = session_view(loaded, "database")  # type: ignore[arg-type]
    assert view.name == "2012-03-31 (database)"
    assert len(view) == len(v) and view.jpeg is v.jpeg
    assert view.positives == "place"  # the recording's text says which positives were used
    # the map view shows the session's GPS fixes, not positions recomputed from the NCLT origin
    np.testing.assert_array_equal(view.lat_lon(), fixes)


def test_session_view_checks_shapes() -> None:
    with pytest.raises(DatasetError, match="x_north has shape"):
        SessionView("s", np.zeros(3, np.int64), np.zeros(2), np.zeros(3), np.zeros(3, np.int32), lambda r: {})


def test_the_recordings_metric_table_prints_no_metres_of_made_up_positions() -> None:
    from types import SimpleNamespace

    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.viz.text import _metric_table

    figures = {f"metric_recall_at_{k}": 0.5 for k in (1, 5, 10, 20)}
    figures |= {"error_median_m": 12.5, "error_p90_m": 40.0, "auc_pr": 0.4, "recall_at_100_precision": 0.1}
    results = SimpleNamespace(summary={"brs": figures}, config=ProtocolConfig())
    real = "\n".join(_metric_table(results, "brs", set(), "radius"))  # type: ignore[arg-type]
    made_up = "\n".join(_metric_table(results, "brs", set(), "place"))  # type: ignore[arg-type]
    assert "within 25 m" in real and "| 12.5 | 40.0 |" in real
    assert "the same place" in made_up and "within" not in made_up
    assert "12.5" not in made_up and "| n/a | n/a |" in made_up
