"""GIST descriptor (Oliva & Torralba, IJCV 2001) with the LMgist reference parameters.

A re-implementation of ``LMgist.m`` (A. Torralba's MATLAB code) with torch FFTs:
``imageSize`` 256, ``orientationsPerScale`` [8 8 8 8], ``numberBlocks`` 4, ``fc_prefilt`` 4,
``boundaryExtension`` 32 -> 32 filters x 16 blocks = 512-D.

Steps per image: scale the gray levels to [0, 255]; prefilter (log, subtract a Gaussian low-pass
of width ``fc_prefilt`` in the frequency domain, divide by the local contrast); pad symmetrically by
32 pixels; filter with each Gabor transfer function of the bank (built in the frequency domain as in
``createGabor.m``); take the magnitude, crop the padding and average over a 4 x 4 grid of blocks.
The output order follows LMgist: filter-major, and within a filter the 16 blocks in column-major
(MATLAB) order.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np
import torch
from numpy.typing import NDArray

from relattr_viz.batching import batch_slices
from relattr_viz.features.preprocess import preprocess_batch

__all__ = ["GistExtractor", "gabor_bank"]

IMAGE_SIZE = 256
ORIENTATIONS: tuple[int, ...] = (8, 8, 8, 8)
NUMBER_BLOCKS = 4
FC_PREFILT = 4.0
BOUNDARY = 32


def gabor_bank(orientations: Sequence[int], n: int) -> NDArray[np.float32]:
    """Transfer functions of the LMgist Gabor bank, ``(F, n, n)``, in unshifted FFT layout."""
    params: list[tuple[float, float, float, float]] = []
    for i, n_or in enumerate(orientations):
        for j in range(n_or):
            params.append((0.35, 0.3 / (1.85**i), 16.0 * n_or**2 / 32.0**2, np.pi / n_or * j))
    coords = np.arange(-n // 2, n // 2, dtype=np.float64)
    fx, fy = np.meshgrid(coords, coords)
    fr = np.fft.fftshift(np.sqrt(fx**2 + fy**2))
    t = np.fft.fftshift(np.angle(fx + 1j * fy))
    bank = np.zeros((len(params), n, n), dtype=np.float64)
    for k, (a, f0, b, theta) in enumerate(params):
        tr = t + theta
        tr = tr + 2 * np.pi * (tr < -np.pi) - 2 * np.pi * (tr > np.pi)
        bank[k] = np.exp(-10.0 * a * (fr / n / f0 - 1.0) ** 2 - 2.0 * b * np.pi * tr**2)
    return bank.astype(np.float32)


def _prefilter_gaussian(n: int, fc: float) -> NDArray[np.float32]:
    s1 = fc / np.sqrt(np.log(2.0))
    coords = np.arange(-n // 2, n // 2, dtype=np.float64)
    fx, fy = np.meshgrid(coords, coords)
    return np.asarray(np.fft.fftshift(np.exp(-(fx**2 + fy**2) / s1**2)), dtype=np.float32)


class GistExtractor:
    """512-D GIST of gray images (256 x 256 centre square), batched, CPU or CUDA."""

    name = "gist"
    input_size = IMAGE_SIZE
    input_fit = "crop"

    def __init__(self, device: str | None = None, batch_size: int = 32) -> None:
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.batch_size = int(batch_size)
        self.dim = sum(ORIENTATIONS) * NUMBER_BLOCKS * NUMBER_BLOCKS
        n_pre = IMAGE_SIZE + 2 * 5
        n_pre += n_pre % 2
        self._n_pre = n_pre
        self._pre = torch.from_numpy(_prefilter_gaussian(n_pre, FC_PREFILT)).to(self.device)
        self._bank = torch.from_numpy(gabor_bank(ORIENTATIONS, IMAGE_SIZE + 2 * BOUNDARY)).to(self.device)

    @property
    def fingerprint(self) -> str:
        """Identifies the algorithm and its parameters (GIST has no learned weights)."""
        spec = f"lmgist:size={IMAGE_SIZE}:or={list(ORIENTATIONS)}:blocks={NUMBER_BLOCKS}:fc={FC_PREFILT}"
        return "gist:" + hashlib.sha256(spec.encode()).hexdigest()[:16] + ":" + spec

    def _prefilt(self, img: NDArray[np.float32]) -> torch.Tensor:
        """LMgist ``prefilt``: ``(B, S, S)`` in [0, 255] -> whitened, contrast-normalised ``(B, S, S)``."""
        w = 5
        x = np.log(img + 1.0)
        x = np.pad(x, ((0, 0), (w, w), (w, w)), mode="symmetric")
        sn = x.shape[1]
        if self._n_pre > sn:
            x = np.pad(x, ((0, 0), (0, self._n_pre - sn), (0, self._n_pre - sn)), mode="symmetric")
        t = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)).to(self.device)
        out = t - torch.fft.ifft2(torch.fft.fft2(t) * self._pre).real
        localstd = torch.sqrt(torch.abs(torch.fft.ifft2(torch.fft.fft2(out**2) * self._pre)))
        out = out / (0.2 + localstd)
        cropped: torch.Tensor = out[:, w : sn - w, w : sn - w]
        return cropped

    def _gist(self, squares: NDArray[np.uint8]) -> NDArray[np.float32]:
        img = squares.astype(np.float32)
        lo = img.reshape(len(img), -1).min(axis=1)[:, None, None]
        img = img - lo
        hi = img.reshape(len(img), -1).max(axis=1)[:, None, None]
        img = 255.0 * img / np.maximum(hi, 1e-12)
        pre = self._prefilt(img).cpu().numpy()
        b = BOUNDARY
        padded = np.pad(pre, ((0, 0), (b, b), (b, b)), mode="symmetric")
        spec = torch.fft.fft2(torch.from_numpy(np.ascontiguousarray(padded)).to(self.device))
        nb = NUMBER_BLOCKS
        side = IMAGE_SIZE // nb  # 256 / 4: LMgist's fix(linspace(0, 256, 5)) blocks are all 64 wide
        n_filters = int(self._bank.shape[0])
        feats = torch.zeros((len(img), n_filters, nb * nb), device=self.device)
        chunk = 1  # one filter at a time: larger chunks are slower on CPU (memory traffic)
        for f0 in range(0, n_filters, chunk):
            bank = self._bank[f0 : f0 + chunk]
            ig = torch.fft.ifft2(spec[:, None] * bank[None])[:, :, b:-b, b:-b].abs()
            blocks = ig.reshape(len(img), len(bank), nb, side, nb, side).mean(dim=(3, 5))
            # blocks[..., row, col]; MATLAB's column-major reshape puts index row + nb * col
            feats[:, f0 : f0 + len(bank)] = blocks.transpose(2, 3).reshape(len(img), len(bank), nb * nb)
        return np.asarray(feats.reshape(len(img), -1).cpu().numpy(), dtype=np.float32)

    def extract(self, images: Sequence[NDArray[np.generic]]) -> NDArray[np.float32]:
        """Gray uint8 images of any size -> ``(B, 512)`` float32 GIST."""
        out = np.zeros((len(images), self.dim), dtype=np.float32)
        for part in batch_slices(len(images), self.batch_size):
            out[part] = self._gist(preprocess_batch(images[part], self.input_size, self.input_fit))
        return out
