"""Photometric copies of training images: the appearance changes a place goes through.

A place is seen by day and by night, in summer and under snow, by a good camera and a poor one.
The relative attributes of a scene (open, natural, perspective, ...) do not change with that, so
the rankers are trained on copies of each OSR training image under such changes, with the
category labels of the original. Each copy gets one change, drawn from a seeded generator:

- ``night``: a strong gamma (2 to 3.5) and gain (0.3 to 0.7), blur, sensor noise;
- ``exposure``: contrast x0.5 to x1.5, brightness +-0.25, gamma 0.6 to 1.6;
- ``low-res``: down to 20-50 % and back up (a small or blurred image);
- ``haze``: blacks lifted towards a light veil (fog, snow glare), noise.

Only intensities change, never geometry: the layout the attributes describe stays where it was.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["AUGMENTATIONS", "augment", "augmented_copies"]

AUGMENTATIONS = ("night", "exposure", "low-res", "haze")

F32 = NDArray[np.float32]


def _night(x: F32, rng: np.random.Generator) -> F32:
    y = np.asarray(np.power(x, rng.uniform(2.0, 3.5)) * rng.uniform(0.3, 0.7), dtype=np.float32)
    y = np.asarray(cv2.GaussianBlur(y, (0, 0), rng.uniform(0.5, 1.5)), dtype=np.float32)
    return y + rng.normal(0.0, rng.uniform(0.01, 0.04), x.shape).astype(np.float32)


def _exposure(x: F32, rng: np.random.Generator) -> F32:
    y = (x - 0.5) * rng.uniform(0.5, 1.5) + 0.5 + rng.uniform(-0.25, 0.25)
    return np.asarray(np.power(np.clip(y, 0.0, 1.0), rng.uniform(0.6, 1.6)), dtype=np.float32)


def _low_res(x: F32, rng: np.random.Generator) -> F32:
    h, w = x.shape
    f = rng.uniform(0.2, 0.5)
    small = cv2.resize(x, (max(8, int(w * f)), max(8, int(h * f))), interpolation=cv2.INTER_AREA)
    return np.asarray(cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR), dtype=np.float32)


def _haze(x: F32, rng: np.random.Generator) -> F32:
    a = rng.uniform(0.2, 0.5)
    y = x * (1.0 - a) + a * rng.uniform(0.6, 1.0)
    return y + rng.normal(0.0, 0.02, x.shape).astype(np.float32)


_KINDS = (_night, _exposure, _low_res, _haze)


def augment(image: NDArray[np.uint8], rng: np.random.Generator) -> NDArray[np.uint8]:
    """One photometric copy of a 2-D gray ``uint8`` image (the change drawn from ``rng``)."""
    x = np.asarray(image, dtype=np.float32) / 255.0
    kind = _KINDS[int(rng.integers(0, len(_KINDS)))]
    y = kind(x, rng)
    return np.asarray(np.clip(y * 255.0, 0.0, 255.0), dtype=np.uint8)


def augmented_copies(
    images: Sequence[NDArray[np.uint8]], copies: int, rng: np.random.Generator
) -> list[list[NDArray[np.uint8]]]:
    """``copies`` rounds of one copy per image: ``out[r][i]`` is round ``r``'s copy of image ``i``."""
    return [[augment(im, rng) for im in images] for _ in range(copies)]
