"""What the thread-independent code fit costs, against the faiss fit it replaced (issue 27).

Run: ``.venv/bin/python benchmarks/bench_code_fit.py [--n 1000 10000] [--dim 1984] [--repeat 1]``.

Synthetic features (a decaying spectrum, float16 as the descriptor channel holds them). For each
training-set size, both paths fit what a model file stores (``fit_code_set``'s work): one PCA of
216 directions shared by pca-sign, ITQ and PQ at 3 and 27 bytes, plus int8.

* **new**: :mod:`relattr_viz.codes` as it is (float64 PCA and ITQ in numpy, float64
  projections, faiss k-means on one thread);
* **old**: the fit before issue 27, rebuilt here from faiss's primitives (``PCAMatrix``,
  ``ITQMatrix``, ``ProductQuantizer`` on faiss's default thread count, float32 projections).

It prints the seconds of each step, the totals and the new/old ratio, with the thread counts.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import faiss
import numpy as np

from relattr_viz.codes import Scheme, fit_code, fit_pca
from relattr_viz.codes._fit import _random_rotation, pq_centroid_count

SIZES = (3, 27)
DIMS = 8 * max(SIZES)


def _features(n: int, d: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lat = rng.standard_normal((n, 128)) * np.linspace(4.0, 0.5, 128)
    x = lat @ rng.standard_normal((128, d)) / np.sqrt(128) + 0.2 * rng.standard_normal((n, d))
    return x.astype(np.float16)


def _timed(steps: dict[str, float], name: str, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    steps[name] = steps.get(name, 0.0) + time.perf_counter() - t0
    return out


def new_path(x: np.ndarray, seed: int = 0) -> dict[str, float]:
    steps: dict[str, float] = {}
    basis = _timed(steps, "pca", fit_pca, x, DIMS, seed)
    for scheme in (Scheme.PCA_SIGN, Scheme.ITQ, Scheme.PQ):
        for b in SIZES:
            _timed(steps, scheme.value, fit_code, scheme, b, x, seed=seed, basis=basis)
    _timed(steps, "int8", fit_code, Scheme.SQ8, 0, x)
    return steps


def _old_pca(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rank = min(DIMS, x.shape[0] - 1)
    pca = faiss.PCAMatrix(x.shape[1], rank)
    pca.train(x)
    mean = faiss.vector_to_array(pca.mean).astype(np.float32)
    comps = faiss.vector_to_array(pca.A).reshape(rank, x.shape[1]).astype(np.float16).astype(np.float32)
    return mean, comps


def _old_project(x32: np.ndarray, mean: np.ndarray, comps: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray((x32 - mean) @ comps.T)


def _old_itq(z: np.ndarray, seed: int) -> None:
    itq = faiss.ITQMatrix(z.shape[1])
    itq.seed = seed
    itq.train(np.ascontiguousarray(z))


def _old_pq(z: np.ndarray, m: int, seed: int) -> None:
    k = pq_centroid_count(z.shape[0])
    pq = faiss.ProductQuantizer(z.shape[1], m, k.bit_length() - 1)
    pq.cp.seed = seed
    pq.cp.min_points_per_centroid = 1
    pq.train(np.ascontiguousarray(z @ _random_rotation(z.shape[1], seed)))


def old_path(x: np.ndarray, seed: int = 0) -> dict[str, float]:
    steps: dict[str, float] = {}
    x32 = np.ascontiguousarray(x, dtype=np.float32)
    mean, comps = _timed(steps, "pca", _old_pca, x32)
    for b in SIZES:
        z = _timed(steps, "pca-sign", _old_project, x32, mean, comps[: 8 * b])
        _timed(steps, "itq", _old_itq, z, seed)
        _timed(steps, "pq", _old_pq, z, b, seed)
    sq = faiss.ScalarQuantizer(x.shape[1], faiss.ScalarQuantizer.QT_8bit)
    _timed(steps, "int8", sq.train, x32)
    return steps


def _best(fn: Callable[[np.ndarray], dict[str, float]], x: np.ndarray, repeat: int) -> dict[str, float]:
    runs = [fn(x) for _ in range(repeat)]
    return min(runs, key=lambda s: sum(s.values()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1000, 10000], help="training-set sizes")
    ap.add_argument("--dim", type=int, default=1984, help="feature dimensions")
    ap.add_argument("--repeat", type=int, default=1, help="runs per path (the fastest is kept)")
    args = ap.parse_args()
    print(
        f"cores {os.cpu_count()}, faiss threads {faiss.omp_get_max_threads()}, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', '-')}, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '-')}"
    )
    for n in args.n:
        x = _features(n, args.dim)
        new, old = _best(new_path, x, args.repeat), _best(old_path, x, args.repeat)
        cells = "  ".join(f"{k} {new[k]:.2f}/{old[k]:.2f}" for k in new)
        tn, to = sum(new.values()), sum(old.values())
        print(f"n={n} D={args.dim}: new/old s  {cells}  | total {tn:.2f} s / {to:.2f} s = {tn / to:.2f}x")


if __name__ == "__main__":
    main()
