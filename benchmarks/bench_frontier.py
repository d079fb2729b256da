"""Benchmark of the compression frontier (``relattr-viz frontier``) on generated descriptors.

Run: ``.venv/bin/python benchmarks/bench_frontier.py`` (``--sizes 1000,30000``, ``--dim``,
``--trials``, ``--draws``, ``--workers``, ``--measure-up-to N``).

Sessions as in ``bench_wholedb.py`` (two sessions of ``n`` frames along one path, attribute scores
following the position, ``--dim``-D features), on a 10 x 10 grid over their extent so that the
class protocol has cells to sample. For each size:

- the **baseline**: what one ``localize --methods brs,rrs`` costs (the class protocol's
  ``--trials`` trials and the whole-database protocol's ``--draws`` draws, N = 8);
- the **frontier**: at sizes up to ``--measure-up-to`` the whole sweep of
  :func:`~relattr_viz.localization.frontier.sweep_frontier` (N = 2..15 for BRS and RRS, codes of
  1..64 bytes, the fixed-size methods, both protocols) is timed; above it, its parts are timed
  (one brs+rrs job at one N, the codes-and-references job) and the sweep is projected as
  ``14 x`` the brs+rrs job plus the codes job, and marked as projected.

Every figure is also given as a ratio to the baseline of the same size.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread per worker, as bench_localize

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_wholedb import make_session

from relattr_viz.localization import DescriptorSet, ProtocolConfig, run_protocol
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.localization.frontier import FIXED_METHODS, sweep_frontier
from relattr_viz.localization.frontier_types import (
    DEFAULT_CODE_BYTES,
    DEFAULT_PROTOTYPE_RANGE,
    FrontierConfig,
)
from relattr_viz.localization.wholedb import run_whole_database


def with_grid(ds: DescriptorSet, bounds: tuple[float, float, float, float]) -> DescriptorSet:
    """``ds`` with a 10 x 10 grid of place classes over ``bounds`` (x0, x1, y0, y1)."""
    x0, x1, y0, y1 = bounds
    col = np.clip(((np.asarray(ds.x) - x0) / (x1 - x0 + 1e-9) * 10).astype(int), 0, 9)
    row = np.clip(((np.asarray(ds.y) - y0) / (y1 - y0 + 1e-9) * 10).astype(int), 0, 9)
    return replace(ds, classes=(row * 10 + col).astype(np.int32))


def sessions(n: int, dim: int) -> tuple[DescriptorSet, DescriptorSet]:
    db, q = make_session(n, dim, 0.0, 1), make_session(n, dim, 3.0, 2)
    xs, ys = np.r_[db.x, q.x], np.r_[db.y, q.y]
    bounds = (float(xs.min()), float(xs.max()), float(ys.min()), float(ys.max()))
    return with_grid(db, bounds), with_grid(q, bounds)


def timed_job(db: DescriptorSet, q: DescriptorSet, proto: ProtocolConfig, draws: int, workers: int) -> float:
    """One class-protocol run and one whole-database run of ``proto``'s methods (a localize)."""
    t0 = time.perf_counter()
    cls = run_protocol(db, q, proto, workers=workers)
    run_whole_database(db, q, proto, WholeDatabaseConfig(draws), workers=workers, codes=cls.codebook)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1000,30000")
    ap.add_argument("--dim", type=int, default=1280)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--draws", type=int, default=10)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--measure-up-to", type=int, default=5000)
    args = ap.parse_args()
    workers = args.workers or os.cpu_count() or 1
    n_sweep = len(DEFAULT_PROTOTYPE_RANGE)
    print(f"frontier: N = {DEFAULT_PROTOTYPE_RANGE[0]}..{DEFAULT_PROTOTYPE_RANGE[-1]}, codes of "
          f"{','.join(map(str, DEFAULT_CODE_BYTES))} B, {args.trials} trials, {args.draws} draws, "
          f"{workers} workers, D = {args.dim}")  # fmt: skip
    print(f"{'frames':>7} {'baseline s':>11} {'frontier s':>11} {'x baseline':>11}  how")
    for n in (int(s) for s in args.sizes.split(",")):
        db, q = sessions(n, args.dim)
        base_cfg = ProtocolConfig(trials=args.trials, methods=("brs", "rrs"), seed=0)
        baseline = timed_job(db, q, base_cfg, args.draws, workers)
        if n <= args.measure_up_to:
            config = FrontierConfig(protocol=base_cfg, whole=WholeDatabaseConfig(args.draws), osr=False)
            t0 = time.perf_counter()
            sweep_frontier(db, q, config, workers=workers)
            total, how = time.perf_counter() - t0, "measured"
        else:
            codes = tuple(f"{s}-{b}B-map" for s in ("pca-sign", "itq", "pq") for b in DEFAULT_CODE_BYTES)
            fixed_cfg = replace(base_cfg, methods=(*FIXED_METHODS, *codes, "chance"))
            fixed = timed_job(db, q, fixed_cfg, args.draws, workers)
            total = n_sweep * baseline + fixed
            how = f"projected: {n_sweep} x baseline + codes-and-references job {fixed:.1f} s"
        print(f"{n:>7} {baseline:>11.1f} {total:>11.1f} {total / baseline:>11.1f}  {how}", flush=True)


if __name__ == "__main__":
    main()
