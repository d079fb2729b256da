"""Benchmark of BRS/RRS localization on generated descriptors.

Run: ``.venv/bin/python benchmarks/bench_localize.py`` (``--quick`` for a short smoke run).

1. Paper-scale protocol: 100 cells x ~125 database and ~125 query images per cell, so that a
   trial (8 sampled cells) has about 1,000 database images and 1,000 queries; every method,
   exact tie-aware AP; time for ``--trials`` (default 100) trials.
2. Scans of 1e4, 1e5, 1e6 database images for one query: BRS (3 bytes) and RRS (27 bytes)
   with the compiled nibble kernel (``scan_packed``, one thread), against exact float L2 on
   1280-D features stored as float16 (converted to float32 in chunks of 8192 rows; squared norms
   precomputed), one query and a block of 64, and against a plain pass over the same packed bytes
   (``np.bitwise_xor.reduce`` over the byte planes, one thread: the bandwidth floor).
3. Peak traced memory (tracemalloc, numpy allocations) of a one-query scan as the database
   grows, and of one protocol trial as the number of queries grows with a fixed database.
4. What the metric-space figures (Recall@K within the radius, top-match error, top-1 PR) add
   to scoring one paper-scale trial: per method, the distances and class metrics alone against
   the same plus the metric-space figures, timed interleaved.

Figures are medians over ``--repeats`` runs, in milliseconds unless said otherwise.
"""

from __future__ import annotations

import os

# numpy's OpenBLAS with 2 threads stalls on the small (256 x 1000) products of a trial whenever
# the cores are shared (measured 10x slower under load); one BLAS thread unless told otherwise.
# Set OPENBLAS_NUM_THREADS yourself to override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.descriptors import brs_code, pointwise_strengths, rank_matrix, rrs_code
from relattr_viz.limits import available_cores
from relattr_viz.localization import DescriptorSet, ProtocolConfig, run_protocol
from relattr_viz.localization.methods import DEFAULT_METHODS
from relattr_viz.packed_scan import PackedDatabase, scan_packed

M, N, K_ABS, D = 6, 8, 10, 1280


def median_ms(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def interleaved_ms(a: Callable[[], Any], b: Callable[[], Any], repeats: int) -> tuple[float, float]:
    """Medians (ms) of ``a`` and ``b`` timed alternately, so that both see the same load."""
    a()
    b()
    ta, tb = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        a()
        t1 = time.perf_counter()
        b()
        t2 = time.perf_counter()
        ta.append(t1 - t0)
        tb.append(t2 - t1)
    return float(np.median(ta) * 1e3), float(np.median(tb) * 1e3)


def make_session(cells: int, per_cell: int, seed: int) -> DescriptorSet:
    """Cell-clustered features; scores and absolute attributes are noisy linear heads on them."""
    rng = np.random.default_rng(seed)
    n = cells * per_cell
    classes = np.repeat(np.arange(cells, dtype=np.int32), per_cell)
    centers = np.random.default_rng(1000).normal(size=(cells, D)).astype(np.float32)
    feats = centers[classes] + 3.0 * rng.standard_normal((n, D), dtype=np.float32)
    w = np.random.default_rng(1001).normal(size=(D, M)).astype(np.float32) / np.sqrt(D)
    a = np.random.default_rng(1002).normal(size=(D, K_ABS)).astype(np.float32) / np.sqrt(D)
    return DescriptorSet(
        utime=np.arange(n, dtype=np.int64),
        x=classes % 10 * 90.0 + rng.uniform(0, 90, size=n),  # cells of 90 x 90 m, as the paper's grid
        y=classes // 10 * 45.0 + rng.uniform(0, 45, size=n),
        classes=classes,
        scores=(feats @ w + 0.3 * rng.standard_normal((n, M), dtype=np.float32)).astype(np.float32),
        absolute=(feats @ a).astype(np.float32),
        features=feats.astype(np.float16),
    )


def bench_protocol(trials: int) -> None:
    print(f"== 1. paper-scale protocol: {trials} trials, every method ==")
    db = make_session(100, 125, seed=1)
    q = make_session(100, 125, seed=2)
    cfg = ProtocolConfig(trials=trials, methods=DEFAULT_METHODS)
    workers = available_cores()  # the cap --workers has (affinity mask, not every core)
    t0 = time.perf_counter()
    res = run_protocol(db, q, cfg, workers=workers)
    total = time.perf_counter() - t0
    t0 = time.perf_counter()
    one = run_protocol(db, q, cfg, workers=1)
    total_one = time.perf_counter() - t0
    assert one.to_dict() == res.to_dict(), "results must not depend on the number of workers"
    t = res.trials[0]
    print(f"trial size: {t.n_database} database x {t.n_queries} queries; methods: {len(cfg.methods)}")
    print(
        f"total {total:.2f} s for {trials} trials on {workers} worker threads "
        f"({total / trials * 1e3:.1f} ms per trial); 1 worker: {total_one:.2f} s "
        f"(threads {total_one / total:.2f}x faster)"
    )
    per_method: dict[str, float] = {}
    for m in cfg.methods:
        single = ProtocolConfig(trials=min(trials, 5), methods=(m,))
        t1 = time.perf_counter()
        run_protocol(db, q, single, workers=1)
        per_method[m] = (time.perf_counter() - t1) / single.trials * 1e3
    print(
        f"{'method':24s} {'mAP':>7s} {'+-':>6s} {'chance':>7s} {'R@1':>6s} {'R@5':>6s} "
        f"{'bytes':>6s} {'ms/trial':>9s}"
    )
    for m, s in res.summary.items():
        print(
            f"{m:24s} {s['map_mean']:7.3f} {s['map_std']:6.3f} {s['chance_mean']:7.3f} "
            f"{s['recall_at_1']:6.3f} {s['recall_at_5']:6.3f} {int(s['bytes_per_descriptor']):6d} "
            f"{per_method[m]:9.1f}"
        )
    print("(ms/trial per method: that method alone, 1 worker, 5 trials; shared descriptors recomputed)")


def packed_sets(
    n: int, seed: int
) -> tuple[PackedDatabase, PackedDatabase, npt.NDArray[np.uint8], npt.NDArray[np.uint8]]:
    rng = np.random.default_rng(seed)
    protos = rng.normal(size=(N, M))
    brs, rrs = [], []
    for start in range(0, n, 1 << 17):
        r = rank_matrix(pointwise_strengths(rng.normal(size=(min(1 << 17, n - start), M)), protos))
        brs.append(brs_code(r))
        rrs.append(rrs_code(r))
    rq = rank_matrix(pointwise_strengths(rng.normal(size=(256, M)), protos))
    return (
        PackedDatabase.from_codes(np.concatenate(brs)),
        PackedDatabase.from_codes(np.concatenate(rrs)),
        brs_code(rq),
        rrs_code(rq),
    )


def floor_pass(db: PackedDatabase) -> None:
    np.bitwise_xor.reduce(db.planes, axis=1)


def l2_scan(
    feats: npt.NDArray[np.float16], sqn: npt.NDArray[np.float32], qf: npt.NDArray[np.float32]
) -> npt.NDArray[np.float32]:
    """Exact float L2 (squared) of queries ``(Q, D)`` against float16 features, chunked."""
    out = np.empty((qf.shape[0], feats.shape[0]), dtype=np.float32)
    qn = (qf * qf).sum(axis=1)
    step = 8192
    for s in range(0, feats.shape[0], step):
        x = feats[s : s + step].astype(np.float32)
        blk = qf @ x.T
        blk *= -2.0
        blk += qn[:, None]
        blk += sqn[None, s : s + step]
        out[:, s : s + step] = blk
    return out


def make_features(n: int, seed: int) -> tuple[npt.NDArray[np.float16], npt.NDArray[np.float32]]:
    rng = np.random.default_rng(seed)
    feats = np.empty((n, D), dtype=np.float16)
    sqn = np.empty(n, dtype=np.float32)
    step = 1 << 15
    for s in range(0, n, step):
        x = rng.standard_normal((min(step, n - s), D), dtype=np.float32).astype(np.float16)
        feats[s : s + step] = x
        xf = x.astype(np.float32)
        sqn[s : s + step] = (xf * xf).sum(axis=1)
    return feats, sqn


SCAN_HEADER = (
    f"{'n':>9s} {'method':6s} {'bytes':>5s} {'floor':>8s} {'scan 1q':>8s} {'xfloor':>7s} "
    f"{'L2 1q':>9s} {'L2 blk/q':>9s} {'L2/scan':>8s} {'L2blk/scan':>10s}"
)


def scan_size(n: int, repeats: int) -> None:
    """One database size: every scan of section 2."""
    brs_db, rrs_db, brs_q, rrs_q = packed_sets(n, seed=n)
    feats, sqn = make_features(n, seed=n + 1)
    qf = np.random.default_rng(5).standard_normal((64, D), dtype=np.float32)
    it = iter(range(10**9))

    def l2_one_query() -> None:
        i = next(it) % qf.shape[0]
        l2_scan(feats, sqn, qf[i : i + 1])

    l2_one = median_ms(l2_one_query, max(2, repeats // 2))
    l2_reps = 1 if n >= 10**6 else repeats
    l2_blk = median_ms(lambda: l2_scan(feats, sqn, qf), l2_reps, warmup=0) / qf.shape[0]
    for name, db, qc in (("brs", brs_db, brs_q), ("rrs", rrs_db, rrs_q)):
        j = iter(range(10**9))
        floor, scan = interleaved_ms(
            lambda db=db: floor_pass(db),
            lambda db=db, qc=qc, j=j: scan_packed(qc[next(j) % 256], db),
            3 * repeats,
        )
        print(
            f"{n:9d} {name:6s} {db.nbytes:5d} {floor:8.3f} {scan:8.3f} {scan / floor:7.2f} "
            f"{l2_one:9.2f} {l2_blk:9.3f} {l2_one / scan:8.0f} {l2_blk / scan:10.1f}"
        )


def bench_scans(sizes: list[int], repeats: int) -> None:
    print("\n== 2. scanning a database for one query (median ms) ==")
    print(
        "floor: np.bitwise_xor.reduce over the packed byte planes; scan 1q: scan_packed, one "
        "query, one thread; L2: float16 features -> float32 chunks, 1 query and a block of 64 "
        "(per query)"
    )
    print(f"bytes per image: brs {M // 2 + M % 2}, rrs {(M * (N + 1) + 1) // 2}, features {2 * D} (float16)")
    print(SCAN_HEADER)
    for n in sizes:
        scan_size(n, repeats)


def traced_peak(fn: Callable[[], Any]) -> float:
    tracemalloc.start()
    tracemalloc.reset_peak()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def bench_memory(sizes: list[int]) -> None:
    print("\n== 3. peak traced memory (MiB, numpy allocations) ==")
    for n in sizes:
        _, rrs_db, _, rrs_q = packed_sets(n, seed=n)
        one = traced_peak(lambda rrs_db=rrs_db, rrs_q=rrs_q: scan_packed(rrs_q[0], rrs_db))
        print(
            f"n={n:9d}: database codes {rrs_db.memory_bytes / 2**20:8.2f}; one-query RRS scan peak {one:8.2f}"
        )
    db = make_session(8, 125, seed=1)
    for per_cell in (125, 500):
        q = make_session(8, per_cell, seed=2)
        cfg = ProtocolConfig(trials=1, methods=("brs", "rrs", "rrs-strength", "nn-feature"))
        peak = traced_peak(lambda q=q, cfg=cfg: run_protocol(db, q, cfg))
        print(f"protocol trial, {len(db)} database x {len(q)} queries (query_block 256): peak {peak:8.2f}")


def bench_metric_cost(repeats: int) -> None:
    from relattr_viz.localization import sample_trials
    from relattr_viz.localization.config import RECALL_KS
    from relattr_viz.localization.methods import method_spec
    from relattr_viz.localization.metrics import metrics_for_block
    from relattr_viz.localization.scan import Accumulator
    from relattr_viz.localization.trial import Trial

    print("\n== 4. metric-space figures: cost per trial (1 thread, ms, medians) ==")
    db = make_session(100, 125, seed=1)
    q = make_session(100, 125, seed=2)
    cfg = ProtocolConfig(trials=1, methods=DEFAULT_METHODS)
    sample = sample_trials(db, q, cfg)[0]
    print(f"{'method':14s} {'class only':>11s} {'+ metric':>9s} {'ratio':>6s}")
    for name in ("brs", "rrs", "rrs-strength", "nn-feature"):
        spec = method_spec(name)
        trial = Trial(db, q, sample, cfg, None)

        def blocks(trial: Trial = trial) -> list[slice]:
            n = trial.q_idx.size
            return [slice(s, min(s + cfg.query_block, n)) for s in range(0, n, cfg.query_block)]

        def class_only(trial: Trial = trial, spec: Any = spec) -> None:
            for b in blocks():
                rel = trial.q_cls[b][:, None] == trial.db_cls[None, :]
                metrics_for_block(trial.distances(spec, b), rel, RECALL_KS)

        def with_metric(trial: Trial = trial, spec: Any = spec) -> None:
            acc = Accumulator()
            for b in blocks():
                acc.add_block(trial, trial.distances(spec, b), b, 0)
            acc.metric()

        a, b = interleaved_ms(class_only, with_metric, repeats)
        print(f"{name:14s} {a:11.1f} {b:9.1f} {b / a:6.2f}")


def warm_up() -> None:
    """Compile (or load from cache) every kernel once, so that no timing includes it."""
    db = make_session(8, 4, seed=0)
    run_protocol(db, db, ProtocolConfig(trials=1, methods=DEFAULT_METHODS), workers=1)
    _, rrs_db, _, rrs_q = packed_sets(16, seed=0)
    scan_packed(rrs_q[:2], rrs_db)
    scan_packed(rrs_q[0], rrs_db)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes and few repeats")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    sizes = [10**4, 10**5] if args.quick else [10**4, 10**5, 10**6]
    trials = 5 if args.quick else args.trials
    repeats = 3 if args.quick else args.repeats
    import numba

    t0 = time.perf_counter()
    warm_up()
    print(
        f"cores: {os.cpu_count()}; numpy {np.__version__} (OPENBLAS_NUM_THREADS="
        f"{os.environ.get('OPENBLAS_NUM_THREADS')}); numba {numba.__version__} (kernels ready in "
        f"{time.perf_counter() - t0:.2f} s: compiled, or loaded from numba's cache); "
        f"load average {os.getloadavg()}"
    )
    bench_protocol(trials)
    bench_scans(sizes, repeats)
    bench_memory(sizes)
    bench_metric_cost(repeats)
    print(f"load average at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
