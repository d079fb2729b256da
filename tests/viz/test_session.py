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
        session="2012-03-31", descriptors=ds, jpeg=v.jpeg, geo=NCLT_GEO, latlon=lambda: fixes
    )
    view = session_view(loaded, "database")  # type: ignore[arg-type]
    assert view.name == "2012-03-31 (database)"
    assert len(view) == len(v) and view.jpeg is v.jpeg
    # the map view shows the session's GPS fixes, not positions recomputed from the NCLT origin
    np.testing.assert_array_equal(view.lat_lon(), fixes)


def test_session_view_checks_shapes() -> None:
    with pytest.raises(DatasetError, match="x_north has shape"):
        SessionView("s", np.zeros(3, np.int64), np.zeros(2), np.zeros(3), np.zeros(3, np.int32), lambda r: {})
