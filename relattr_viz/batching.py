"""The one batch loop: the slices that cover ``n`` items ``size`` at a time.

Feature extraction, the attribute model's heads and context ranker, and training's backbone
passes all walk their inputs this way::

    for part in batch_slices(len(images), 32):
        out[part] = extract(images[part])
"""

from __future__ import annotations

from collections.abc import Iterator

__all__ = ["batch_slices"]


def batch_slices(n: int, size: int) -> Iterator[slice]:
    """``slice(0, size)``, ``slice(size, 2 * size)``, ... up to ``n`` (the last one may be
    shorter; none when ``n`` is 0). ``size`` below 1 counts as 1."""
    step = max(1, int(size))
    for start in range(0, n, step):
        yield slice(start, min(start + step, n))
