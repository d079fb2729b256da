"""Feature extraction speed of every registered extractor on NCLT-size frames.

Run: ``.venv/bin/python benchmarks/bench_features.py`` (``--frames``, ``--repeats``,
``--device``). Frames are 1232 x 1616 gray (an upright Ladybug3 Cam5 frame at full size); each
extractor sees them exactly as convert hands them over. The baseline, timed in the same run, is
the preprocessing alone (centre square, resize), which every extractor also pays. Figures are
medians over ``--repeats`` runs, after one warm-up run.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from relattr_viz.features import extractor_names, get_extractor, preprocess_batch


def median_s(fn: Callable[[], Any], repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default=None, help="cpu or cuda (default: CUDA when present)")
    args = ap.parse_args()
    import torch

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (1616, 1232), dtype=np.uint8) for _ in range(args.frames)]
    print(
        f"{args.frames} frames of 1232 x 1616 gray, median of {args.repeats}; cores {os.cpu_count()}, "
        f"torch {torch.__version__} ({torch.get_num_threads()} threads); load {os.getloadavg()}"
    )
    print(f"{'extractor':28s} {'device':6s} {'dim':>5s} {'frames/s':>9s} {'x preprocess':>13s}")
    for name in extractor_names():
        ext = get_extractor(name, device=args.device)
        base = median_s(lambda ext=ext: preprocess_batch(frames, ext.input_size), args.repeats)
        t = median_s(lambda ext=ext: ext.extract(frames), args.repeats)
        device = str(getattr(ext, "device", "cpu"))
        print(f"{name:28s} {device:6s} {ext.dim:5d} {args.frames / t:9.1f} {t / base:13.1f}")


if __name__ == "__main__":
    main()
