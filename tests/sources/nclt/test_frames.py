"""Frame processing: rotation, resizing, undistortion maps (parse, cache, remap)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from relattr_viz.errors import DatasetError
from relattr_viz.sources.nclt.frames import FrameOptions, load_u2d, parse_u2d, process_image


def _u2d_text(width: int, height: int, shift: int) -> str:
    """A map that moves content ``shift`` pixels: undistorted(r, c) = stored(r, c + shift)."""
    rows, cols = np.mgrid[0:height, 0:width]
    lines = [f"{width},{height}"]
    lines += [
        f"{r} {c} {r} {min(c + shift, width - 1)}" for r, c in zip(rows.ravel(), cols.ravel(), strict=True)
    ]
    return "\n".join(lines) + "\n"


def _encode(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".tiff", img)
    assert ok
    return buf.tobytes()


def test_rotation_resize_and_gray() -> None:
    stored = np.zeros((40, 60, 3), np.uint8)
    stored[:10, :10] = 255  # stored top-left
    f = process_image(_encode(stored), FrameOptions(scale=0.5, grayscale=True))
    assert f.image.shape == (30, 20)  # upright and halved: stored width 60 -> height 30
    assert f.image[:5, -5:].mean() > 200  # top-left turned clockwise lands top-right
    dec = cv2.imdecode(np.frombuffer(f.jpeg, np.uint8), cv2.IMREAD_UNCHANGED)
    assert dec.ndim == 2 and dec.shape == (30, 20)


def test_undecodable_bytes_raise_value_error() -> None:
    with pytest.raises(ValueError, match="decodable"):
        process_image(b"not an image", FrameOptions())
    with pytest.raises(ValueError, match="decodable"):
        process_image(b"", FrameOptions())


def test_u2d_parse_remap_and_cache(tmp_path: Path) -> None:
    w, h = 24, 16
    p = tmp_path / "U2D_Cam5_24X16.txt"
    p.write_text(_u2d_text(w, h, shift=3))
    umap = parse_u2d(p.read_text(), p)
    assert (umap.width, umap.height) == (w, h)
    stored = np.zeros((h, w), np.uint8)
    stored[:, 10] = 255
    frame = process_image(_encode(stored), FrameOptions(scale=1.0, grayscale=True), umap)
    # undistort first (column 10 moves to 7), then rotate clockwise: column c -> row c
    assert int(np.argmax(frame.image.mean(axis=1))) == 7
    cache = tmp_path / "cache"
    first = load_u2d(p, cache_dir=cache)
    assert len(list(cache.glob("*.npz"))) == 1
    again = load_u2d(p, cache_dir=cache)
    np.testing.assert_array_equal(first.map1, again.map1)
    np.testing.assert_array_equal(first.map1, umap.map1)
    # a map of the wrong size for the image is a clear problem
    with pytest.raises(ValueError, match="undistortion map is 24x16"):
        process_image(_encode(np.zeros((10, 10), np.uint8)), FrameOptions(grayscale=True), umap)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("no numbers here\n1 2 3 4\n", "first line must give the map size"),
        ("2,2\n0 0 0 0\n0 1 0 1\n1 0 1 0\n", "expected 4 pixel lines"),
        ("2,2\n0 0 0 0\n0 1 x 1\n", "non-number"),
        ("2,2\n0 0 0 0\n0 1 0\n", "4 numbers per line"),
        ("5,5\n0 0 0 0\n0 1 0 1\n1 0 1 0\n1 1 1 1\n", "header says 5x5"),
    ],
)
def test_bad_u2d_maps(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "bad.txt"
    with pytest.raises(DatasetError, match=needle) as ei:
        parse_u2d(text, p)
    assert str(p) in str(ei.value)
