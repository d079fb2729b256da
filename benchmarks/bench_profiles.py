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

from relattr_viz.conversion.describer import load_describer
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.sample import generate_sample
from relattr_viz.sources.nclt.session import locate_session


def _size(path: Path) -> int:
    return (
        path.stat().st_size
        if path.is_file()
        else sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    )


def writer_only(frames: int, rounds: int = 3) -> None:
    """The writers alone on the same synthetic frames (20 kB images, 1280-dim descriptors): what
    the profile itself costs, without decoding, resizing or the model."""
    import io

    import numpy as np

    from relattr_viz.grid import GridSpec
    from relattr_viz.mcapio.channels import DescriptorChannelInfo
    from relattr_viz.mcapio.protobuf import ProtobufEncoder
    from relattr_viz.mcapio.ros2.encoder import Ros2Encoder
    from relattr_viz.mcapio.writer import FrameRecord, SessionWriter

    rng = np.random.default_rng(0)
    grid = GridSpec().resolve((-800.0, 200.0, -400.0, 200.0))
    channel = DescriptorChannelInfo("m", "0" * 64, "f", 1280, tuple("abcdef"), ("g", "h"))
    recs = [
        FrameRecord(
            utime=1_344_081_600_000_000 + 200_000 * i,
            jpeg=rng.bytes(20_000),
            xyz=rng.normal(size=3),
            quat_xyzw=np.array([0.0, 0.0, 0.6, 0.8]),
            class_id=i % 100,
            scores=rng.normal(size=6).astype(np.float32),
            absolute=rng.normal(size=2).astype(np.float32),
            feature=rng.normal(size=1280).astype(np.float16),
        )
        for i in range(frames)
    ]
    best: dict[str, tuple[float, int]] = {}
    for _ in range(rounds):
        for name, enc in (("foxglove", ProtobufEncoder()), ("ros2", Ros2Encoder(5))):
            buf = io.BytesIO()
            t0 = time.perf_counter()
            w = SessionWriter(buf, grid, 5, {"session": "s"}, descriptors=channel, encoder=enc)
            for r in recs:
                w.add(r)
            w.finish()
            secs = time.perf_counter() - t0
            if name not in best or secs < best[name][0]:
                best[name] = (secs, len(buf.getvalue()))
    t_base, b_base = best["foxglove"]
    print(f"writer only, {frames} synthetic frames, best of {rounds}")
    for name, (secs, size) in best.items():
        print(
            f"{name:9s} {size / 1e6:8.2f} MB ({size / b_base:.3f} x)  {1e3 * secs / frames:6.3f} ms/frame "
            f"({secs / t_base:.3f} x)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=400, help="frames per sample session (the demo's 400)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument(
        "--repeat", type=int, default=2, help="rounds, in alternating order (the fastest of each is shown)"
    )
    ap.add_argument("--writer-only", action="store_true", help="only the writers, on synthetic frames")
    args = ap.parse_args()
    writer_only(args.frames)
    if args.writer_only:
        return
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
