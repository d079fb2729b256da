"""The renderer's textures: tileable noise for the ground, the clouds and the leaves (drawn from the
world's seed, so the same world looks the same), and each ground class's colour and texture
strength in a season."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from relattr_viz.sample.season import GROUND_SUMMER, GROUND_TEXTURE, GROUND_WINTER, Season
from relattr_viz.sample.world import Ground

__all__ = ["ground_palette", "noise_tiles"]

F = npt.NDArray[np.float32]


def _noise_tile(rng: np.random.Generator, size: int, beta: float) -> F:
    """A tileable ``size x size`` noise in [0, 1] with a 1/f^beta spectrum."""
    white = rng.standard_normal((size, size))
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.fftfreq(size)[None, :]
    amp = 1.0 / np.maximum(np.hypot(fx, fy), 1.0 / size) ** beta
    field = np.real(np.fft.ifft2(np.fft.fft2(white) * amp))
    field = (field - field.min()) / (field.max() - field.min())
    return np.asarray(field, dtype=np.float32)


def noise_tiles(seed: int) -> tuple[F, F, F]:
    """(fine 256 x 256, coarse 1024 x 1024, leaf 128 x 128) noise tiles of the world ``seed``."""
    rng = np.random.default_rng([seed, 7])
    fine = _noise_tile(rng, 256, 0.6)
    coarse = _noise_tile(rng, 1024, 1.6)
    leaf = _noise_tile(rng, 128, 0.35)
    return fine, coarse, leaf


def ground_palette(season: Season) -> tuple[F, F]:
    """Per ground class (its value): the BGR colour ``(n, 3)`` and the texture strength ``(n,)``."""
    table = GROUND_WINTER if season.snow else GROUND_SUMMER
    rgb = np.zeros((len(Ground), 3), np.float32)
    tex = np.zeros(len(Ground), np.float32)
    for g in Ground:
        rgb[g.value] = table[g]
        tex[g.value] = GROUND_TEXTURE[g] * (0.5 if season.snow else 1.0)
    return rgb, tex
