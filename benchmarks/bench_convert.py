"""Convert throughput on a generated session of real-size (1616 x 1232) Ladybug3 TIFFs.

Prints frames per second of the convert stage (``stages.run_convert``, as ``relattr-viz convert``
runs it: opening the session and, with descriptors, loading the shipped model are timed too) with
1 and 2 workers (with and without the descriptor channel) beside a bare loop that does only what
any converter must do (read, decode, rotate, resize, JPEG-encode), measured in the same run. Each
figure is the median of --repeats runs.

    python benchmarks/bench_convert.py [--frames 200] [--repeats 3] [--descriptors]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.stages.convert import ConvertRequest, SourceOptions, run_convert


def make_session(root: Path, frames: int) -> None:
    date = "2012-08-04"
    cam = root / "images" / date / "lb3" / "Cam5"
    cam.mkdir(parents=True)
    (root / "ground_truth").mkdir()
    rng = np.random.default_rng(0)
    t0 = 1_344_081_600_000_000
    base = cv2.resize(rng.integers(0, 255, (77, 101, 3), dtype=np.uint8), (1616, 1232))
    for i in range(frames):
        img = np.roll(base, 8 * i, axis=1)
        cv2.imwrite(str(cam / f"{t0 + 1_000_000 + 200_000 * i}.tiff"), img, [cv2.IMWRITE_TIFF_COMPRESSION, 1])
    ut = np.arange(t0, t0 + 1_000_000 + 200_000 * frames + 1_000_000, 10_000)
    s = (ut - t0) / 1e6
    lines = [f"{u},{0.0:.6f},{-700 + si:.6f},0,0,0,1.5708" for u, si in zip(ut, s, strict=True)]
    (root / "ground_truth" / f"groundtruth_{date}.csv").write_text("\n".join(lines) + "\n")


def bare_loop(root: Path, scale: float) -> float:
    files = sorted((root / "images" / "2012-08-04" / "lb3" / "Cam5").glob("*.tiff"))
    t = time.perf_counter()
    for f in files:
        img = cv2.imdecode(np.frombuffer(f.read_bytes(), np.uint8), cv2.IMREAD_COLOR)
        img = cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE)
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    return len(files) / (time.perf_counter() - t)


def time_convert(root: Path, out: Path, workers: int, scale: float, descriptors: bool) -> float:
    """Frames per second of one convert stage (the session opened and, with ``descriptors``, the
    shipped model loaded inside the timing, as the command does)."""
    request = ConvertRequest(
        source=SourceOptions(root=root, session="2012-08-04"),
        out=out,
        options=ConvertOptions(scale=scale, workers=workers),
        descriptors=descriptors,
        force=True,
    )
    t = time.perf_counter()
    s = run_convert(request)
    return s.frames_written / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--descriptors", action="store_true", help="also time the descriptor channel")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        make_session(root, args.frames)
        out = root / "out.mcap"
        rows: dict[str, list[float]] = {}
        for _ in range(args.repeats):
            rows.setdefault("bare loop (read, rotate, resize, JPEG)", []).append(bare_loop(root, args.scale))
            rows.setdefault("convert, 1 worker", []).append(time_convert(root, out, 1, args.scale, False))
            rows.setdefault("convert, 2 workers", []).append(time_convert(root, out, 2, args.scale, False))
            if args.descriptors:
                rows.setdefault("convert + descriptors, 1 worker", []).append(
                    time_convert(root, out, 1, args.scale, True)
                )
                rows.setdefault("convert + descriptors, 2 workers", []).append(
                    time_convert(root, out, 2, args.scale, True)
                )
        med = {k: statistics.median(v) for k, v in rows.items()}
        base = med["bare loop (read, rotate, resize, JPEG)"]
        one = med["convert, 1 worker"]
        print(f"{args.frames} frames of 1616x1232 TIFF, scale {args.scale}, median of {args.repeats}")
        print(f"{'what':42s} {'frames/s':>9s} {'x bare':>7s} {'x 1 worker':>10s}")
        for k, v in med.items():
            print(f"{k:42s} {v:9.1f} {v / base:7.2f} {v / one:10.2f}")
        if args.descriptors:
            for w in ("1 worker", "2 workers"):
                ratio = med[f"convert, {w}"] / med[f"convert + descriptors, {w}"]
                print(f"descriptor channel cost, {w}: convert takes {ratio:.2f}x as long")


if __name__ == "__main__":
    main()
