"""Photometric training copies: seeded, same shape, intensities changed, layout kept."""

from __future__ import annotations

import numpy as np

from relattr_viz.attributes.augment import augment, augmented_copies


def _scene() -> np.ndarray:
    img = np.full((64, 64), 200, dtype=np.uint8)  # bright sky on top
    img[32:] = 60  # dark ground below
    return img


def test_copies_are_seeded_and_keep_shape_and_dtype() -> None:
    images = [_scene(), _scene()[:, :40]]
    a = augmented_copies(images, 3, np.random.default_rng(7))
    b = augmented_copies(images, 3, np.random.default_rng(7))
    assert len(a) == 3 and all(len(r) == 2 for r in a)
    for ra, rb in zip(a, b, strict=True):
        for x, y, src in zip(ra, rb, images, strict=True):
            assert x.dtype == np.uint8 and x.shape == src.shape
            np.testing.assert_array_equal(x, y)
    assert augmented_copies(images, 0, np.random.default_rng(0)) == []


def test_copies_change_intensities_but_keep_the_layout() -> None:
    rng = np.random.default_rng(0)
    img = _scene()
    changed = 0
    for _ in range(40):
        out = augment(img, rng).astype(np.float64)
        changed += int(np.abs(out - img).mean() > 2)
        # no change moves the scene: the sky stays brighter than the ground
        assert out[:24].mean() > out[40:].mean()
    assert changed >= 30  # almost every copy differs visibly from the original
