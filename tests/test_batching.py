"""The one batch loop (relattr_viz/batching.py)."""

from __future__ import annotations

import pytest

from relattr_viz.batching import batch_slices


@pytest.mark.parametrize(("n", "size"), [(0, 4), (1, 4), (7, 3), (9, 3), (5, 0), (5, -2), (3, 100)])
def test_the_slices_cover_every_item_once_in_order(n: int, size: int) -> None:
    parts = list(batch_slices(n, size))
    covered = [i for part in parts for i in range(n)[part]]
    assert covered == list(range(n))
    step = max(1, size)
    assert all(part.stop - part.start == step for part in parts[:-1])
    assert all(0 < part.stop - part.start <= step for part in parts)
