"""Size and convert time of the two output profiles on the same session: the built-in sample's
first session (as the demo makes it, scale 1), converted with the shipped model, once as one MCAP file
(foxglove, the baseline) and once as a rosbag2 folder (ros2).

    python benchmarks/bench_profiles.py [--frames 400] [--workers 1]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from relattr_viz.convert import ConvertOptions, convert_session, load_describer
from relattr_viz.nclt.session import locate_session
from relattr_viz.sample import generate_sample


def _size(path: Path) -> int:
    return (
        path.stat().st_size
        if path.is_file()
        else sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=400, help="frames per sample session (the demo's 400)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument(
        "--repeat", type=int, default=2, help="rounds, in alternating order (the fastest of each is shown)"
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        info = generate_sample(base / "sample", seed=0, frames_per_session=args.frames)
        date = info.sessions[0].date
        source = locate_session(info.root, date)
        describer = load_describer()
        outs = {"foxglove": base / f"{date}.mcap", "ros2": base / date}
        best: dict[str, tuple[int, float, int]] = {}
        for r in range(args.repeat):
            order = ("foxglove", "ros2") if r % 2 == 0 else ("ros2", "foxglove")
            for profile in order:
                opts = ConvertOptions(scale=1.0, workers=args.workers, profile=profile)
                t0 = time.perf_counter()
                s = convert_session(source, outs[profile], opts, model=describer, force=True)
                secs = time.perf_counter() - t0
                if profile not in best or secs < best[profile][1]:
                    best[profile] = (s.frames_written, secs, _size(outs[profile]))
        n, t_base, b_base = best["foxglove"]
        print(f"session {date} of the built-in sample, {n} frames, workers {args.workers}")
        print(f"best of {args.repeat} rounds each, in alternating order")
        for profile, (frames, secs, size) in best.items():
            print(
                f"{profile:9s} {size / 1e6:8.2f} MB ({size / b_base:.3f} x)  "
                f"{secs:6.2f} s ({secs / t_base:.3f} x)  {frames / secs:6.1f} frames/s"
            )


if __name__ == "__main__":
    main()
