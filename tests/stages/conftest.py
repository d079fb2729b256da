"""Fixtures of the stage tests: a small OSR-named image folder."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from relattr_viz.attributes.osr import OSR_CATEGORIES


@pytest.fixture
def osr_dir(tmp_path: Path) -> Path:
    """A flat OSR-named folder of 3 small gray images per category, one brightness per category."""
    root = tmp_path / "osr"
    root.mkdir()
    rng = np.random.default_rng(0)
    for k, cat in enumerate(OSR_CATEGORIES):
        for i in range(3):
            img = np.clip(rng.normal(20 * k + 40, 20, (64, 64)), 0, 255).astype(np.uint8)
            cv2.imwrite(str(root / f"{cat}_{i}.jpg"), img)
    return root
