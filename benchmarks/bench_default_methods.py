"""What the default methods (the yardstick) cost beside the paper's set, on generated descriptors.

Run: ``.venv/bin/python benchmarks/bench_default_methods.py`` (``--sizes 1000,30000``,
``--queries 1000``, ``--dim 5952``, ``--trials 10``, ``--draws 10``, ``--workers 1``).

For each database size, two sessions with the real dimensions (M = 6 pointwise scores integer-
rounded so that BRS/RRS tie as on real data, 8 absolute attributes, ``--dim``-D float16 features:
5,952 for the shipped model) over a square campus of 20 x 20 place cells; the database has
``n`` frames, the queries ``--queries`` (nn-feature's exact L2 over 30,000 x 30,000 frames of
5,952-D would time the feature, not the methods). Then, in the same run and on the same arrays,
the wall time of the class protocol (``--trials`` trials) and of the whole-database protocol
(``--draws`` draws, reusing the class protocol's codes, as ``localize`` does) for:

- ``paper``: ``--methods paper``, the old default (the paper's methods and the references);
- ``default``: the yardstick (``DEFAULT_METHODS``: brs and rrs each beside ``pq-*-osr`` and
  ``pq-*-map``, nn-feature, chance), the OSR fits made beforehand on 800 generated training
  vectors (the model file holds them: loading them is not the run's work).

It prints both and their ratio, per protocol and in total.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see bench_localize.py: one BLAS thread per worker
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import time

import numpy as np

from relattr_viz.codes import Scheme, fit_code_set
from relattr_viz.localization import DEFAULT_METHODS, PAPER_METHODS, DescriptorSet, ProtocolConfig
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.localization.run import run_protocol
from relattr_viz.localization.wholedb import run_whole_database

M, K_ABS, CELLS, SIDE_M = 6, 8, 20, 2000.0


def make_session(n: int, dim: int, seed: int) -> DescriptorSet:
    """``n`` frames at random places of a square campus, scores and features that follow the place."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0, SIDE_M, n), rng.uniform(0, SIDE_M, n)
    cell = np.minimum(x // (SIDE_M / CELLS), CELLS - 1) * CELLS + np.minimum(y // (SIDE_M / CELLS), CELLS - 1)
    place = np.stack([np.sin(x / 150), np.cos(y / 200), np.sin((x + y) / 300), np.cos(x / 90)], axis=1)
    basis = np.random.default_rng(1).normal(size=(4, M))
    scores = np.round(4 * place @ basis + rng.normal(0, 0.7, size=(n, M))).astype(np.float32)
    feats = np.empty((n, dim), dtype=np.float16)
    lift = np.random.default_rng(2).normal(size=(4, dim)).astype(np.float32)
    for s in range(0, n, 4096):  # float16 in blocks: 30,000 x 5,952 float32 at once is 714 MB
        block = place[s : s + 4096].astype(np.float32) @ lift
        feats[s : s + 4096] = block + rng.normal(0, 0.5, size=block.shape).astype(np.float32)
    return DescriptorSet(
        utime=np.arange(n, dtype=np.int64),
        x=x,
        y=y,
        classes=cell.astype(np.int32),
        scores=scores,
        absolute=np.abs(place @ rng.normal(size=(4, K_ABS))).astype(np.float32),
        features=feats,
    )


def time_set(
    db: DescriptorSet, q: DescriptorSet, methods: tuple[str, ...], args: argparse.Namespace, osr: object
) -> tuple[float, float]:
    cfg = ProtocolConfig(trials=args.trials, seed=0, methods=methods)
    t0 = time.perf_counter()
    res = run_protocol(db, q, cfg, workers=args.workers, code_fits=osr)  # type: ignore[arg-type]
    t1 = time.perf_counter()
    run_whole_database(
        db, q, res.config, WholeDatabaseConfig(draws=args.draws), workers=args.workers, codes=res.codebook
    )
    return t1 - t0, time.perf_counter() - t1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,30000", help="database frames, comma-separated")
    ap.add_argument("--queries", type=int, default=1000)
    ap.add_argument("--dim", type=int, default=5952)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--draws", type=int, default=10)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    osr = fit_code_set(make_session(800, args.dim, 9).features, [(Scheme.PQ, 3), (Scheme.PQ, 27)], seed=0)
    print(f"queries {args.queries}, dim {args.dim}, trials {args.trials}, draws {args.draws}, ", end="")
    print(f"workers {args.workers}")
    print(f"{'database':>9} {'set':>8} {'class s':>8} {'whole s':>8} {'total s':>8}")
    for n in (int(v) for v in args.sizes.split(",")):
        db, q = make_session(n, args.dim, 0), make_session(args.queries, args.dim, 1)
        times = {}
        for name, methods in (("paper", PAPER_METHODS), ("default", DEFAULT_METHODS)):
            cls, whole = time_set(db, q, methods, args, osr)
            times[name] = (cls, whole, cls + whole)
            print(f"{n:>9} {name:>8} {cls:8.2f} {whole:8.2f} {cls + whole:8.2f}", flush=True)
        ratio = [d / p for d, p in zip(times["default"], times["paper"], strict=True)]
        print(f"{n:>9} {'ratio':>8} {ratio[0]:8.2f} {ratio[1]:8.2f} {ratio[2]:8.2f}  (default / paper)")


if __name__ == "__main__":
    main()
