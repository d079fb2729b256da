"""Benchmark of the whole-database (VPR) protocol on generated descriptors.

Run: ``.venv/bin/python benchmarks/bench_wholedb.py`` (``--sizes 1000,30000``, ``--dim``,
``--draws``, ``--workers``, ``--full`` to also time every method together at the largest size).

Two sessions of ``n`` frames each along the same 2-D path (1 m apart, queries 3 m off it), with
pointwise attribute scores that follow the position plus noise (integer-rounded so that BRS/RRS
tie as on real data), ``--dim``-D float16 features and 10 absolute attributes. For each size and
each method, the wall time of :func:`~relattr_viz.localization.wholedb.run_whole_database` with
that method alone and **one** draw of prototypes (the cost of one draw; methods that do not
depend on prototypes are scored once whatever ``--draws`` is), then the cost of the default
protocol (``--draws`` draws) per method, projected from it as ``draws x`` one draw for
prototype-dependent methods and measured for every method together at the smallest size.

Baselines in the same run:

- the float-matrix path at the smallest size: the whole ``Q x N`` BRS distance matrix from the
  rank matrices and the metric figures on it in one go (what the blocks avoid), and its memory
  at the largest size (``Q x N`` float64);
- ``nn-feature`` (exact L2 on the full features), the one method whose cost does not shrink with
  the code: every figure is also given as a ratio to it.

Peak traced memory (tracemalloc, numpy allocations) of one brs draw at each size is printed beside.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see bench_localize.py: one BLAS thread per worker

import argparse
import time
import tracemalloc

import numpy as np

from relattr_viz.descriptors import brs_distance, pointwise_strengths, rank_matrix
from relattr_viz.limits import available_cores
from relattr_viz.localization import ALL_METHODS, DescriptorSet, ProtocolConfig
from relattr_viz.localization.config import METRIC_KS, WholeDatabaseConfig
from relattr_viz.localization.methods import method_spec
from relattr_viz.localization.metric_space import planar_distances, top_matches
from relattr_viz.localization.metrics import metrics_for_block
from relattr_viz.localization.results import MetricTrialMetrics
from relattr_viz.localization.wholedb import draw_prototypes, run_whole_database

M, K_ABS = 6, 10


def make_session(n: int, dim: int, offset: float, seed: int) -> DescriptorSet:
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=np.float64)
    side = int(np.sqrt(n)) + 1  # a boustrophedon path over a square, 1 m a frame
    row, col = np.divmod(t, side)
    x = np.where(row % 2 == 0, col, side - 1 - col) * 1.0 + offset
    y = row * 30.0
    basis = np.random.default_rng(1).normal(size=(4, M))
    place = np.stack([np.sin(x / 40), np.cos(y / 60), np.sin((x + y) / 90), np.cos(x / 25)], axis=1)
    scores = np.round(4 * place @ basis + rng.normal(0, 0.7, size=(n, M))).astype(np.float32)
    feats = np.repeat(place, dim // 4 + 1, axis=1)[:, :dim] + rng.normal(0, 0.5, size=(n, dim))
    return DescriptorSet(
        utime=np.arange(n, dtype=np.int64),
        x=x,
        y=y,
        classes=np.zeros(n, dtype=np.int32),
        scores=scores,
        absolute=np.round(place @ rng.normal(size=(4, K_ABS))).astype(np.float32),
        features=feats.astype(np.float16),
    )


def time_method(db: DescriptorSet, q: DescriptorSet, method: str, draws: int, workers: int) -> float:
    cfg = ProtocolConfig(methods=(method,), seed=0)
    t0 = time.perf_counter()
    run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=draws), workers=workers)
    return time.perf_counter() - t0


def float_matrix_path(db: DescriptorSet, q: DescriptorSet) -> float:
    """BRS of one draw the direct way: the whole Q x N matrices at once (no blocks, no packing)."""
    t0 = time.perf_counter()
    protos = draw_prototypes(np.arange(len(db)), 8, 0, 1)[0]
    d = brs_distance(
        rank_matrix(pointwise_strengths(q.scores, db.scores[protos])),
        rank_matrix(pointwise_strengths(db.scores, db.scores[protos])),
    ).astype(np.float64)
    metres = planar_distances(q.x, q.y, db.x, db.y)
    pos = metres <= 25.0
    keep = pos.any(axis=1)
    d, pos = d[keep], pos[keep]
    _, rec = metrics_for_block(d, pos, METRIC_KS)
    qxy, dxy = np.c_[q.x[keep], q.y[keep]], np.c_[db.x, db.y]
    MetricTrialMetrics.from_blocks({k: [rec[k]] for k in METRIC_KS}, [top_matches(d, pos, qxy, dxy)])
    return time.perf_counter() - t0


def peak_mib(db: DescriptorSet, q: DescriptorSet, workers: int) -> float:
    tracemalloc.start()
    run_whole_database(db, q, ProtocolConfig(methods=("brs",)), WholeDatabaseConfig(draws=1), workers=workers)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1000,30000", help="database = query frames, comma-separated")
    ap.add_argument("--dim", type=int, default=1280, help="feature dimension (nn-feature)")
    ap.add_argument("--draws", type=int, default=WholeDatabaseConfig.draws, help="draws of the default run")
    ap.add_argument("--workers", type=int, default=available_cores())
    ap.add_argument("--methods", default=",".join(ALL_METHODS))
    ap.add_argument("--full", action="store_true", help="also time all methods together at the largest size")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    print(
        f"whole-database protocol: database = queries = {sizes}, D = {args.dim}, M = {M}, N = 8, 25 m, "
        f"{args.workers} workers; cores {os.cpu_count()}, load {tuple(round(v, 2) for v in os.getloadavg())}"
    )
    small = make_session(200, args.dim, 0.0, 0), make_session(200, args.dim, 3.0, 1)
    run_whole_database(*small, ProtocolConfig(), WholeDatabaseConfig(draws=1), workers=1)  # compile kernels
    for n in sizes:
        db, q = make_session(n, args.dim, 0.0, 0), make_session(n, args.dim, 3.0, 1)
        print(f"\n{n:,} x {n:,} frames: seconds for one draw, and for the default {args.draws} draws")
        one = {m: time_method(db, q, m, 1, args.workers) for m in methods}
        base = one.get("nn-feature", float("nan"))
        print(f"  {'method':24s} {'1 draw s':>9s} {'x nn-feature':>12s} {f'{args.draws} draws s':>11s}")
        total = 0.0
        for m in methods:
            per = args.draws if method_spec(m).uses_prototypes else 1
            total += one[m] * per
            print(f"  {m:24s} {one[m]:9.2f} {one[m] / base:12.3f} {one[m] * per:11.1f}")
        print(f"  {'sum (projected default)':24s} {'':9s} {'':12s} {total:11.1f}")
        print(
            f"  peak traced memory, one brs draw: {peak_mib(db, q, args.workers):.0f} MiB "
            f"(a Q x N float64 matrix: {n * n * 8 / 2**20:,.0f} MiB)"
        )
        if n == min(sizes):
            flat = float_matrix_path(db, q)
            print(
                f"  baseline, float-matrix path (brs, one draw, whole Q x N at once): {flat:.2f} s; "
                f"blocked packed scan / float matrix = {one.get('brs', float('nan')) / flat:.2f}"
            )
            t0 = time.perf_counter()
            cfg = ProtocolConfig(methods=tuple(methods))
            run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=args.draws), workers=args.workers)
            print(f"  measured: every method together, {args.draws} draws: {time.perf_counter() - t0:.1f} s")
        elif args.full and n == max(sizes):
            t0 = time.perf_counter()
            cfg = ProtocolConfig(methods=tuple(methods))
            run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=args.draws), workers=args.workers)
            print(f"  measured: every method together, {args.draws} draws: {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
