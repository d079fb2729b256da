"""Describer speed against bare EfficientNet-Lite0 inference, on NCLT-size frames.

Run: ``.venv/bin/python benchmarks/bench_features.py`` (``--frames``, ``--repeats``,
``--device``). Frames are 1232 x 1616 gray (an upright Ladybug3 Cam5 frame at full size).

Baseline, timed in the same run and interleaved with every candidate so that both see the same
load: bare EfficientNet-Lite0 inference at 224 px (fp32, torch eager, ImageNet classifier
included, batch 32) on tensors that are already made, so it pays no preprocessing at all.

Candidates:

- every shipped model's describer, as convert runs it: preprocessing (square, resize), features
  and heads (``AttributeModel.describe``), batches of 32;
- every registered feature extractor alone (preprocessing + features).

Each figure is the median over ``--repeats`` rounds after one warm-up; ``x bare`` is the
candidate's throughput over the baseline's (>= 1.0: at least as fast as the bare network).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--device", default=None, help="cpu or cuda (default: CUDA when present)")
    ap.add_argument(
        "--only", action="append", default=[], help="time only candidates whose label holds this text"
    )
    args = ap.parse_args()
    import torch

    from relattr_viz.attributes.model import load_model, shipped_models
    from relattr_viz.features import extractor_names, get_extractor
    from relattr_viz.features.efficientnet import EfficientNetLite0, load_imagenet_state_dict

    device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (1616, 1232), dtype=np.uint8) for _ in range(args.frames)]
    bare = EfficientNetLite0()
    bare.load_state_dict(load_imagenet_state_dict())
    bare.eval().to(device)
    x = torch.randn(32, 3, 224, 224, device=device)

    def bare_run() -> None:
        with torch.inference_mode():
            for _ in range(0, args.frames, 32):
                bare(x)
        if device.type == "cuda":
            torch.cuda.synchronize()

    candidates: dict[str, Callable[[], Any]] = {}
    for name, path in shipped_models().items():
        model = load_model(path, device=str(device))
        candidates[f"describer {name}"] = lambda model=model: model.describe(frames, batch_size=32)
    for name in extractor_names():
        ext = get_extractor(name, device=str(device))
        candidates[f"features  {name}"] = lambda ext=ext: ext.extract(frames)

    if args.only:
        candidates = {k: v for k, v in candidates.items() if any(o in k for o in args.only)}
    print(
        f"{args.frames} frames of 1232 x 1616 gray, median of {args.repeats}; device {device}; cores "
        f"{os.cpu_count()}, torch {torch.__version__} ({torch.get_num_threads()} threads); "
        f"load {tuple(round(v, 2) for v in os.getloadavg())}"
    )
    print(f"{'what':44s} {'frames/s':>9s} {'x bare':>7s}")
    bare_run()
    bare_times: list[float] = []
    for label, fn in candidates.items():
        fn()  # warm-up
        times: list[float] = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            bare_run()
            bare_times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        own = float(np.median(times))
        base = float(np.median(bare_times[-args.repeats :]))
        print(f"{label:44s} {args.frames / own:9.1f} {base / own:7.2f}")
    label = "bare EfficientNet-Lite0 224 px (baseline)"
    print(f"{label:44s} {args.frames / np.median(bare_times):9.1f} {1.0:7.2f}")


if __name__ == "__main__":
    main()
