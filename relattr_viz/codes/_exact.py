"""The parts of a code fit that must not depend on the machine or its thread count.

Measured on faiss 1.16 (``benchmarks/bench_code_fit.py`` and ``tests/codes/test_fit_threads.py``):
``PCAMatrix`` and ``ITQMatrix`` give different float32 bits under 1 and 2 OpenMP threads (their
BLAS reductions split differently), and so does numpy's float32 matrix product under 1 and 2
OpenBLAS threads; ITQ's 50 sign iterations then carry a last-bit change into a different
rotation, and every code downstream of the PCA into different bytes. So:

* the PCA (mean, covariance or Gram matrix, eigenvectors) and ITQ are computed here in float64
  numpy and rounded to what is stored (float16 directions, float32 rotation and mean): a
  thread split changes float64 results by about 1e-16 relative, far below those roundings;
  eigenvector signs are fixed (largest entry positive), directions without variance dropped;
* projections are float64 products rounded to float32 (:func:`project64`);
* faiss's k-means (PQ) runs under :func:`faiss_single_thread`, one OpenMP thread, restored after;
* ITQ's iterations (small ``k x k`` SVDs) run under :func:`numpy_blas_single_thread` where numpy's
  OpenBLAS can be found: not for the bits (float64 already fixes them) but for the time, since
  OpenBLAS threads that wait on a busy machine made 50 SVDs of 216 x 216 take 18 s instead of 1 s.
"""

from __future__ import annotations

import contextlib
import ctypes
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "ITQ_ITERATIONS",
    "blas_threads",
    "faiss_single_thread",
    "fit_itq64",
    "numpy_blas_single_thread",
    "principal_directions",
    "project64",
]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

#: ITQ's alternating iterations (faiss's ``ITQMatrix`` default, and Gong & Lazebnik's 50)
ITQ_ITERATIONS = 50
_BLOCK = 1024  # rows per float64 block (a 1024 x 5952 float64 block is 49 MB)
#: eigenvalues below this share of the largest are a direction without variance
_REL_EIG = 1e-10


@contextlib.contextmanager
def faiss_single_thread() -> Iterator[None]:
    """faiss (and the OpenMP BLAS it bundles) on one thread inside, the caller's count after.

    ``omp_set_num_threads`` sets the calling thread's count only: a trial thread fitting a code
    does not change what other threads of the run use.
    """
    import faiss

    before = int(faiss.omp_get_max_threads())
    faiss.omp_set_num_threads(1)
    try:
        yield
    finally:
        faiss.omp_set_num_threads(before)


#: one thread changes numpy's process-wide BLAS thread count at a time (re-entrant: nesting is safe)
_BLAS_LOCK = threading.RLock()


def _numpy_openblas() -> Any:
    """numpy's bundled OpenBLAS (``scipy_openblas64_``, numpy >= 2 wheels), or None elsewhere."""
    root = Path(np.__file__).resolve().parent.parent
    for pattern in ("numpy.libs/*openblas*.so*", "numpy/.dylibs/*openblas*.dylib"):
        for path in sorted(root.glob(pattern)):
            try:
                lib = ctypes.CDLL(str(path))  # already loaded by numpy: the same handle
            except OSError:
                continue
            if hasattr(lib, "scipy_openblas_set_num_threads64_"):
                return lib
    return None


@contextlib.contextmanager
def numpy_blas_single_thread() -> Iterator[None]:
    """numpy's OpenBLAS on one thread inside, the count it had after (the count is process-wide,
    so concurrent users take turns under a lock); nothing where the library cannot be found."""
    lib = _numpy_openblas()
    if lib is None:
        yield
        return
    with _BLAS_LOCK:
        before = int(lib.scipy_openblas_get_num_threads64_())
        lib.scipy_openblas_set_num_threads64_(1)
        try:
            yield
        finally:
            lib.scipy_openblas_set_num_threads64_(before)


def blas_threads() -> int | None:
    """numpy's OpenBLAS thread count now (None where it cannot be found)."""
    lib = _numpy_openblas()
    return None if lib is None else int(lib.scipy_openblas_get_num_threads64_())


def column_mean(x: npt.NDArray[Any]) -> F64:
    """Float64 mean of the rows, summed block by block in row order (no BLAS, no threads)."""
    total = np.zeros(x.shape[1], dtype=np.float64)
    for s in range(0, x.shape[0], _BLOCK):
        total += np.sum(x[s : s + _BLOCK], axis=0, dtype=np.float64)
    out: F64 = total / float(x.shape[0])
    return out


def _fix_signs(rows: F64) -> F64:
    # an eigenvector's sign is arbitrary: make each row's largest-magnitude entry positive
    pick = np.argmax(np.abs(rows), axis=1)
    signs = np.sign(rows[np.arange(rows.shape[0]), pick])
    signs[signs == 0] = 1.0
    out: F64 = rows * signs[:, None]
    return out


def principal_directions(x: npt.NDArray[Any], dims: int) -> tuple[F64, F64]:
    """Mean ``(D,)`` and up to ``dims`` principal directions ``(r, D)`` (rows, orthonormal, by
    decreasing variance) of ``x`` ``(n, D)``, in float64; ``r`` counts the directions with
    variance (at most ``n - 1``). The ``n x n`` Gram matrix when ``n <= D``, else the covariance."""
    n, d = x.shape
    mean = column_mean(x)
    if n <= d:
        xc = np.asarray(x, dtype=np.float64) - mean[None, :]
        w, u = np.linalg.eigh(xc @ xc.T)
        order = np.argsort(w)[::-1][: min(dims, n - 1)]
        keep = order[w[order] > _REL_EIG * max(float(w[order[0]]), 0.0)]
        rows = u[:, keep].T @ xc
        rows /= np.linalg.norm(rows, axis=1, keepdims=True)
    else:
        cov = np.zeros((d, d), dtype=np.float64)
        for s in range(0, n, _BLOCK):
            b = np.asarray(x[s : s + _BLOCK], dtype=np.float64) - mean[None, :]
            cov += b.T @ b
        w, v = np.linalg.eigh(cov)
        order = np.argsort(w)[::-1][:dims]
        keep = order[w[order] > _REL_EIG * max(float(w[order[0]]), 0.0)]
        rows = np.ascontiguousarray(v[:, keep].T)
    return mean, _fix_signs(rows)


def project64(x: npt.NDArray[Any], mean: npt.NDArray[Any], rows: npt.NDArray[Any]) -> F32:
    """``(x - mean) @ rows.T`` in float64, block by block, rounded to float32."""
    m = np.asarray(mean, dtype=np.float64)
    r_t = np.ascontiguousarray(np.asarray(rows, dtype=np.float64).T)
    out = np.empty((x.shape[0], r_t.shape[1]), dtype=np.float32)
    for s in range(0, x.shape[0], _BLOCK):
        out[s : s + _BLOCK] = (np.asarray(x[s : s + _BLOCK], dtype=np.float64) - m[None, :]) @ r_t
    return out


def fit_itq64(z: npt.NDArray[Any], start: F64, iterations: int = ITQ_ITERATIONS) -> F64:
    """ITQ (Gong & Lazebnik, CVPR 2011) in float64: the rotation ``R`` ``(k, k)`` that makes
    ``sign(z R)`` closest to ``z R``, alternating ``B = sign(z R)`` and the orthogonal Procrustes
    step ``R = U W^T`` for ``z^T B = U S W^T``, from the orthonormal ``start``."""
    v = np.asarray(z, dtype=np.float64)
    r = np.asarray(start, dtype=np.float64)
    with numpy_blas_single_thread():
        for _ in range(iterations):
            b = np.where(v @ r >= 0.0, 1.0, -1.0)
            u, _s, wt = np.linalg.svd(v.T @ b)
            r = u @ wt
    return r
