"""Small generated descriptor sets for the protocol tests (tests/localization/): D-dimensional
features around a centre per cell, M pointwise scores, K absolute attributes, and a context model."""

from __future__ import annotations

import numpy as np

from relattr_viz.descriptors import pointwise_strengths
from relattr_viz.localization import DescriptorSet

M, K, D = 6, 5, 16


def make_set(n: int, cells: list[int], seed: int, noise: float = 1.0) -> DescriptorSet:
    """``n`` images in ``cells`` (a cell may repeat; -1 is no cell): features around a centre per
    cell, M pointwise scores and K absolute attributes linear in them."""
    rng = np.random.default_rng(seed)
    classes = rng.choice(np.array(cells, dtype=np.int32), size=n).astype(np.int32)
    centers = np.random.default_rng(123).normal(size=(100, D)).astype(np.float32) * 3
    feats = centers[classes % 100] + rng.normal(size=(n, D)).astype(np.float32) * noise
    w = np.random.default_rng(7).normal(size=(D, M)).astype(np.float32)
    a = np.random.default_rng(8).normal(size=(D, K)).astype(np.float32)
    return DescriptorSet(
        utime=np.arange(n, dtype=np.int64),
        x=rng.normal(size=n),
        y=rng.normal(size=n),
        classes=classes,
        scores=(feats @ w).astype(np.float32),
        absolute=(feats @ a).astype(np.float32),
        features=feats.astype(np.float16),
    )


def context(qf: np.ndarray, pf: np.ndarray) -> np.ndarray:
    """A set model: strength of p_i w.r.t. q depends on q beyond a shift."""
    w = np.random.default_rng(7).normal(size=(D, M)).astype(np.float32)
    qs, ps = qf.astype(np.float32) @ w, pf.astype(np.float32) @ w
    s = pointwise_strengths(qs, ps)
    s[:, :, 1:] += 2.0 * np.tanh(qs[:, :, None] * ps.T[None, :, :] / 10.0)
    return s
