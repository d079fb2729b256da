"""Generated descriptor sets for the equal-bytes methods' tests (tests/localization/test_codebook.py,
test_frontier.py): places with D-dimensional features and M pointwise scores."""

from __future__ import annotations

import numpy as np

from relattr_viz.localization import DescriptorSet

M, D = 6, 256


def make_set(n: int, cells: int, seed: int, dim: int = D, absolute: bool = False) -> DescriptorSet:
    """``n`` images of ``cells`` places: features around a centre per place, M pointwise scores
    linear in them (and, with ``absolute``, 8 absolute attributes)."""
    rng = np.random.default_rng(seed)
    classes = rng.integers(0, cells, size=n).astype(np.int32)
    centers = np.random.default_rng(99).normal(size=(cells, dim)).astype(np.float32) * 2
    feats = centers[classes] + rng.normal(size=(n, dim)).astype(np.float32)
    w = np.random.default_rng(7).normal(size=(dim, M)).astype(np.float32)
    return DescriptorSet(
        utime=np.arange(n, dtype=np.int64),
        x=classes * 100.0 + rng.normal(size=n),
        y=rng.normal(size=n),
        classes=classes,
        scores=(feats @ w).astype(np.float32),
        absolute=np.abs(feats[:, :8]).astype(np.float32) if absolute else None,
        features=feats.astype(np.float16),
    )
