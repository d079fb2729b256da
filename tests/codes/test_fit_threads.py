"""Code fits give the same bytes under 1 and 2 threads (OpenMP, OpenBLAS, MKL and faiss's own count).

Each fit runs in a fresh interpreter (the BLAS libraries read their thread counts at load time),
which prints a sha256 of every fitted array and of the codes of a few held-out vectors. On
faiss's PCAMatrix and ITQMatrix (the fit before issue 27) the PCA directions, ITQ rotations and PQ
centroids differed between the two.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

_CHILD = r"""
import hashlib, json, sys
import numpy as np, faiss
faiss.omp_set_num_threads(int(sys.argv[1]))
from relattr_viz.codes import fit_code, fit_pca
from relattr_viz.codes._exact import blas_threads

def h(a):
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()

out = {"faiss_threads": int(faiss.omp_get_max_threads()), "blas_threads": blas_threads()}
rng = np.random.default_rng(3)
# n <= D (the PCA's Gram matrix): every scheme at 3 and 27 bytes; n > D (its covariance): one
# code of each kind downstream of that PCA
for (n, d), sizes in (((300, 384), (3, 27)), ((600, 256), (3,))):
    x = (rng.standard_normal((n, 32)) @ rng.standard_normal((32, d))
         + 0.3 * rng.standard_normal((n, d))).astype(np.float16)
    held = rng.standard_normal((40, d)).astype(np.float32)
    basis = fit_pca(x, 216, seed=1)
    out[f"{n}x{d} pca"] = [h(basis.mean), h(basis.components), basis.rank]
    for scheme in ("pca-sign", "itq", "pq"):
        for nbytes in sizes:
            c = fit_code(scheme, nbytes, x, seed=1, basis=basis if nbytes == 27 else None)
            arrays = [c.rotation, c.centroids, c.basis.components, c.basis.mean]
            out[f"{n}x{d} {scheme} {nbytes}"] = [
                *(h(a) for a in arrays if a is not None), h(c.encode(held)), h(c.prepare_queries(held))
            ]
    c = fit_code("int8", 0, x)
    out[f"{n}x{d} int8"] = [h(c.sq_trained), h(c.encode(held))]
print(json.dumps(out))
"""


def _fit_hashes(threads: int) -> dict[str, object]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(threads)
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(threads)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out: dict[str, object] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def test_every_scheme_fits_the_same_bytes_under_one_and_two_threads() -> None:
    one, two = _fit_hashes(1), _fit_hashes(2)
    assert one.pop("faiss_threads") == 1 and two.pop("faiss_threads") == 2  # the counts took effect
    assert (one.pop("blas_threads"), two.pop("blas_threads")) in ((1, 2), (None, None))
    assert len(one) == (1 + 3 * 2 + 1) + (1 + 3 + 1)  # every scheme and size was fitted
    differ = sorted(k for k in one if one[k] != two.get(k))
    assert not differ, f"fits differ between 1 and 2 threads: {differ}"


def test_a_fit_leaves_the_thread_counts_as_they_were() -> None:
    import faiss
    import numpy as np

    from relattr_viz.codes import fit_code
    from relattr_viz.codes._exact import blas_threads, numpy_blas_single_thread

    before = faiss.omp_get_max_threads()
    blas = blas_threads()
    faiss.omp_set_num_threads(2)
    try:
        x = np.random.default_rng(0).standard_normal((80, 32)).astype(np.float32)
        fit_code("pq", 2, x)
        fit_code("itq", 2, x)
        assert faiss.omp_get_max_threads() == 2
        assert blas_threads() == blas
        with numpy_blas_single_thread(), numpy_blas_single_thread():  # nested: restored once, at the end
            assert blas_threads() in (1, None)
        assert blas_threads() == blas
    finally:
        faiss.omp_set_num_threads(before)
