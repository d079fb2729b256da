"""A stand-in for a descriptor computed elsewhere: a seeded random projection of the features
that ``relattr-viz export`` wrote, saved as ``--ext`` reads it (the README's VPR journey).

    python scripts/random_projection.py db.npz q.npz --dim 256 --out rp
    # -> rp_db.npz, rp_q.npz (descriptors, names)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("database", type=Path, help="the database's export (.npz)")
    parser.add_argument("queries", type=Path, help="the queries' export (.npz)")
    parser.add_argument("--dim", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="rp", help="prefix of the two files written")
    args = parser.parse_args()
    sets = [np.load(p, allow_pickle=False) for p in (args.database, args.queries)]
    d = int(sets[0]["features"].shape[1])
    proj = np.random.default_rng(args.seed).standard_normal((d, args.dim)) / np.sqrt(args.dim)
    for role, data in zip(("db", "q"), sets, strict=True):
        vectors = (data["features"].astype(np.float32) @ proj).astype(np.float32)
        np.savez(f"{args.out}_{role}.npz", descriptors=vectors, names=data["names"])
        print(f"wrote {args.out}_{role}.npz: {vectors.shape[0]} x {vectors.shape[1]}")


if __name__ == "__main__":
    main()
