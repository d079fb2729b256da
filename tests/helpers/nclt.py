"""The frames of the generated NCLT-layout sessions (the ``make_session`` fixture writes them)."""

from __future__ import annotations

import numpy as np


def stored_frame(i: int, width: int, height: int) -> np.ndarray:
    """A stored (on its side) colour frame: a bright block in the stored top-left corner, and the
    frame index encoded as the gray level of the bottom-right block."""
    img = np.full((height, width, 3), 60, dtype=np.uint8)
    bw, bh = width // 4, height // 4
    img[:bh, :bw] = 250
    img[-bh:, -bw:] = (i * 7) % 200 + 20
    return img
