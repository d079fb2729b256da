"""The preprocessing contract shared by training (OSR) and deployment (NCLT frames, VPR photos).

Input: a grayscale ``uint8`` image of any size and aspect (H x W; an H x W x 1 array is accepted,
and an H x W x 3 BGR array is converted to gray with OpenCV's weights). It is brought to a square
in one of two ways, the extractor's ``input_fit``:

- ``crop``: the largest centred square is cut out (an upright NCLT frame loses its top and bottom,
  a landscape photo its sides);
- ``squash``: the whole frame is resized to the square, aspect not kept (nothing is lost).

Then it is resized with ``cv2.INTER_AREA`` (``cv2.INTER_CUBIC`` when it must be enlarged) to the
extractor's input size. OSR images are square (256 x 256), so both fits give the same input for
them: training and deployment see the same form, one gray square of the same size.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from relattr_viz.errors import DatasetError

__all__ = ["INPUT_FITS", "as_gray_uint8", "center_crop_square", "preprocess", "preprocess_batch"]

#: How an image is made square before resizing (see the module docstring).
INPUT_FITS = ("crop", "squash")


def as_gray_uint8(image: NDArray[np.generic]) -> NDArray[np.uint8]:
    """Return ``image`` as a 2-D ``uint8`` gray array, or raise :class:`DatasetError`."""
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    elif arr.ndim == 3 and arr.shape[2] == 3:
        if arr.dtype != np.uint8:
            raise DatasetError(f"colour image must be uint8, got {arr.dtype}")
        arr = cv2.cvtColor(np.ascontiguousarray(arr), cv2.COLOR_BGR2GRAY)
    if arr.ndim != 2:
        raise DatasetError(f"expected a grayscale H x W image, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise DatasetError(f"expected a uint8 image, got {arr.dtype}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise DatasetError(f"empty image of shape {arr.shape}")
    return np.ascontiguousarray(arr)


def center_crop_square(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Crop the largest centred square out of a 2-D image."""
    h, w = image.shape[:2]
    side = min(h, w)
    top = (h - side) // 2
    left = (w - side) // 2
    return image[top : top + side, left : left + side]


def preprocess(image: NDArray[np.generic], size: int, fit: str = "crop") -> NDArray[np.uint8]:
    """Gray ``uint8`` -> square (``fit``) -> ``size`` x ``size`` ``uint8`` (INTER_AREA when shrinking)."""
    if size < 1:
        raise DatasetError(f"input size must be positive, got {size}")
    if fit not in INPUT_FITS:
        raise DatasetError(f"input fit must be one of {list(INPUT_FITS)}, got {fit!r}")
    gray = as_gray_uint8(image)
    square = center_crop_square(gray) if fit == "crop" else gray
    h, w = square.shape
    if h == size and w == size:
        return np.ascontiguousarray(square)
    interp = cv2.INTER_AREA if h >= size and w >= size else cv2.INTER_CUBIC
    out = cv2.resize(square, (size, size), interpolation=interp)
    return np.asarray(out, dtype=np.uint8)


def preprocess_batch(
    images: Sequence[NDArray[np.generic]], size: int, fit: str = "crop"
) -> NDArray[np.uint8]:
    """Apply :func:`preprocess` to each image; returns a ``(B, size, size)`` ``uint8`` array."""
    if len(images) == 0:
        return np.zeros((0, size, size), dtype=np.uint8)
    return np.stack([preprocess(im, size, fit) for im in images], axis=0)
