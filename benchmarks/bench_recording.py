"""What a Rerun recording adds to a localization run: time and bytes per query.

Generates a synthetic run (a trajectory through the default 10 x 10 grid, class-dependent
descriptors, 640 x 480 JPEGs), then times, several times over:

* ``run_protocol`` (the localization without a recording), and
* the same plus what ``localize --rrd`` adds: every ranked method explained over the shown
  trial (``viz.explain.explain``), the trial's PR curves, and ``visualize`` to a temporary ``.rrd``,

and prints the medians, the recording's own time and bytes per query, and the time ratio
(goal: under 1.25). ``--keep PATH`` also writes one recording to PATH (to look at it).

    python benchmarks/bench_recording.py [--database 400] [--queries 300] [--repeat 5] [--keep REC.rrd]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import (
    DescriptorSet,
    LocalizationResults,
    ProtocolConfig,
    TrialDetail,
    run_protocol,
)
from relattr_viz.viz.explain import explain, pr_curves
from relattr_viz.viz.recording import visualize
from relattr_viz.viz.session import SessionView


def _trajectory(n: int, rng: np.random.Generator, grid: PlaceGrid) -> tuple[np.ndarray, np.ndarray]:
    """A closed loop through the grid's middle (x north, y east), with a little noise."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ce, cn = (grid.east_min + grid.east_max) / 2, (grid.north_min + grid.north_max) / 2
    ae, an = 0.4 * (grid.east_max - grid.east_min), 0.4 * (grid.north_max - grid.north_min)
    y = ce + ae * np.cos(t) + 0.1 * ae * np.sin(3 * t) + rng.normal(0, 3, n)
    x = cn + an * np.sin(t) + 0.2 * an * np.cos(2 * t) + rng.normal(0, 3, n)
    return x, y


def _jpeg(text: str, color: tuple[int, int, int], size: tuple[int, int] = (640, 480)) -> bytes:
    img = np.zeros((size[1], size[0], 3), dtype=np.uint8)
    img[:] = (40, 40, 40)
    cv2.rectangle(img, (20, 20), (size[0] - 20, size[1] - 20), color, -1)
    cv2.putText(img, text, (40, size[1] // 2), cv2.FONT_HERSHEY_SIMPLEX, 2.0, (0, 0, 0), 5)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return bytes(buf.tobytes())


def synthetic_session(
    name: str, n: int, grid: PlaceGrid, rng: np.random.Generator, centres: np.ndarray, prefix: str
) -> tuple[DescriptorSet, SessionView]:
    """A session's descriptor set (class-dependent scores) and its view with pre-made JPEGs."""
    x, y = _trajectory(n, rng, grid)
    cls = grid.classify(x, y)
    utime = (1_333_200_000_000_000 + np.arange(n, dtype=np.int64) * 200_000).astype(np.int64)
    c = np.where(cls < 0, 0, cls)
    scores = (centres[c] + rng.normal(0, 0.8, (n, centres.shape[1]))).astype(np.float32)
    absolute = scores[:, :8].copy()
    features = np.repeat(scores, 4, axis=1).astype(np.float16)
    ds = DescriptorSet(
        utime=utime, x=x, y=y, classes=cls, scores=scores, absolute=absolute, features=features
    )
    palette = [
        (60 + (37 * k) % 180, 60 + (91 * k) % 180, 60 + (53 * k) % 180) for k in range(grid.num_classes)
    ]
    images = {i: _jpeg(f"{prefix} {i} {grid.label(int(cls[i]))}", palette[int(c[i])]) for i in range(n)}

    def jpeg(rows: Sequence[int]) -> dict[int, bytes]:
        return {int(r): images[int(r)] for r in rows}

    view = SessionView(name=name, utime=utime, x_north=x, y_east=y, class_id=cls, jpeg=jpeg)
    return ds, view


def synthetic_run(
    n_db: int = 400, n_q: int = 300, trials: int = 20, seed: int = 0
) -> tuple[PlaceGrid, DescriptorSet, DescriptorSet, SessionView, SessionView, ProtocolConfig]:
    grid = PlaceGrid()
    rng = np.random.default_rng(seed)
    centres = rng.normal(0, 1.0, (grid.num_classes, 16))
    db, dbv = synthetic_session("synthetic (database)", n_db, grid, rng, centres, "db")
    q, qv = synthetic_session("synthetic (queries)", n_q, grid, rng, centres, "q")
    config = ProtocolConfig(trials=trials, classes=8, prototypes=8, seed=seed)
    return grid, db, q, dbv, qv, config


def localize(db: DescriptorSet, q: DescriptorSet, config: ProtocolConfig) -> LocalizationResults:
    return run_protocol(db, q, config)


def record(
    grid: PlaceGrid,
    db: DescriptorSet,
    q: DescriptorSet,
    views: tuple[SessionView, SessionView],
    results: LocalizationResults,
    out: Path,
    method: str = "brs",
) -> tuple[Path | None, TrialDetail]:
    """What ``run_record`` does for a run: explain, the PR curves, the recording."""
    curves = pr_curves(db, q, results.config, 0)
    names = tuple(f"attribute {j}" for j in range(np.asarray(db.scores).shape[1]))
    detail, explanation = explain(db, q, results.config, 0, method, row_names=names, pr_curves=curves)
    path = visualize(grid, views[0], views[1], results, detail, out, force=True, explanation=explanation)
    return path, detail


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--database", type=int, default=400)
    ap.add_argument("--queries", type=int, default=300)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--keep", type=Path, default=None, help="also write one recording here")
    args = ap.parse_args(argv)
    grid, db, q, dbv, qv, config = synthetic_run(args.database, args.queries, args.trials)
    loc_wall: list[float] = []
    loc_cpu: list[float] = []
    rec_wall: list[float] = []
    rec_cpu: list[float] = []
    sizes: list[int] = []
    results = localize(db, q, config)  # warm-up (imports, caches)
    with tempfile.TemporaryDirectory() as tmp:
        _, detail = record(grid, db, q, (dbv, qv), results, Path(tmp) / "warmup.rrd")
        for i in range(args.repeat):
            w0, c0 = time.perf_counter(), time.process_time()
            results = localize(db, q, config)
            w1, c1 = time.perf_counter(), time.process_time()
            path, detail = record(grid, db, q, (dbv, qv), results, Path(tmp) / f"run{i}.rrd")
            w2, c2 = time.perf_counter(), time.process_time()
            loc_wall.append(w1 - w0)
            loc_cpu.append(c1 - c0)
            rec_wall.append(w2 - w1)
            rec_cpu.append(c2 - c1)
            assert path is not None
            sizes.append(path.stat().st_size)
    if args.keep is not None:
        record(grid, db, q, (dbv, qv), results, args.keep)
    n = max(len(detail.queries), 1)
    med = statistics.median
    size = med(sizes)
    # the ratio of each pass (localization, then its recording, back to back) is robust to a
    # machine whose load changes between passes
    ratio_wall = med([(lw + rw) / lw for lw, rw in zip(loc_wall, rec_wall, strict=True)])
    ratio_cpu = med([(lc + rc) / lc for lc, rc in zip(loc_cpu, rec_cpu, strict=True)])
    print(
        f"synthetic run: {args.database} database / {args.queries} query images, {args.trials} trials, "
        f"{len(config.methods)} methods; the recording shows trial 0 of brs: {n} queries, k = {config.top_k}"
    )
    print(f"medians of {args.repeat} passes          wall (ms)   CPU (ms, all threads)")
    print(f"localization (the protocol)      {med(loc_wall) * 1e3:9.1f}   {med(loc_cpu) * 1e3:9.1f}")
    print(f"recording (explain, PR, .rrd)    {med(rec_wall) * 1e3:9.1f}   {med(rec_cpu) * 1e3:9.1f}")
    print(f"recording per query              {med(rec_wall) / n * 1e3:9.2f}   {med(rec_cpu) / n * 1e3:9.2f}")
    print(f"file: {size / 1e6:.2f} MB = {size / n / 1e3:.1f} kB per query")
    print(
        f"time ratio with / without the recording: wall {ratio_wall:.3f}, CPU {ratio_cpu:.3f} (goal < 1.25)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
