"""Frame columns and thumbnails (relattr_viz/viz/columns.py)."""

from __future__ import annotations

import pytest

from relattr_viz.errors import DatasetError
from relattr_viz.viz.columns import jpeg_size, make_thumbnail
from tests.helpers.recording import jpeg_of_text


def test_thumbnail_keeps_aspect_and_reads_size() -> None:
    data = jpeg_of_text("x", (640, 480))
    assert jpeg_size(data) == (640, 480)
    t = make_thumbnail(data, 160)
    assert (t.width, t.height) == (160, 120)
    assert jpeg_size(t.jpeg) == (160, 120)
    small = make_thumbnail(jpeg_of_text("y", (100, 50)), 160)
    assert (small.width, small.height) == (160, 80)
    with pytest.raises(DatasetError, match="not a decodable JPEG"):
        make_thumbnail(b"\xff\xd8garbage", 160)
