"""Four sessions of the built-in sample campus, for trying convert-many and localize-many.

The sample has two days (a summer and a winter drive). This writes them twice, the second time with
another number of frames (other places along the same routes) and dated two weeks later, so that
the long-term matrix has pairs from the same season and pairs across seasons:

    2026-06-21 summer, 2026-07-05 summer, 2026-12-21 winter, 2027-01-04 winter

    python scripts/matrix_sample.py OUT [--frames 120] [--size 154x202]
    relattr-viz convert-many OUT/nclt --all --out OUT/mcap --scale 1
    relattr-viz localize-many OUT/mcap -o OUT/matrix.json --rrd recordings/matrix.rrd

The sample is not NCLT: its numbers are not the paper's.
"""

from __future__ import annotations

import argparse
import datetime as dt
import shutil
import tempfile
from pathlib import Path

from relattr_viz.sample import generate_sample

SHIFT_DAYS = 14


def _shifted(root: Path, date: str, out: Path) -> str:
    """Copy session ``date`` of the sample at ``root`` into ``out``, SHIFT_DAYS later."""
    shift_us = SHIFT_DAYS * 86_400_000_000
    new = (dt.date.fromisoformat(date) + dt.timedelta(days=SHIFT_DAYS)).isoformat()
    src, dst = root / "images" / date / "lb3" / "Cam5", out / "images" / new / "lb3" / "Cam5"
    dst.mkdir(parents=True)
    for f in src.iterdir():
        shutil.copyfile(f, dst / f"{int(f.stem) + shift_us}{f.suffix}")
    lines = (root / "ground_truth" / f"groundtruth_{date}.csv").read_text().splitlines()
    shifted = [f"{int(ln.split(',', 1)[0]) + shift_us},{ln.split(',', 1)[1]}" for ln in lines if ln]
    (out / "ground_truth").mkdir(exist_ok=True)
    (out / "ground_truth" / f"groundtruth_{new}.csv").write_text("\n".join(shifted) + "\n")
    return new


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--frames", type=int, default=120, help="frames per session")
    ap.add_argument("--size", default="154x202", help="upright frame WIDTHxHEIGHT")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    root = args.out / "nclt"
    first = generate_sample(root, seed=0, frames_per_session=args.frames, image_size=(width, height))
    with tempfile.TemporaryDirectory() as tmp:
        second = generate_sample(
            Path(tmp), seed=0, frames_per_session=args.frames + 7, image_size=(width, height)
        )
        later = [_shifted(Path(tmp), d, root) for d in second.dates]
    print(f"wrote {root}: sessions {', '.join(sorted([*first.dates, *later]))}")


if __name__ == "__main__":
    main()
