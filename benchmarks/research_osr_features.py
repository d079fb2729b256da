"""Research (issue 19, item 5): cache the OSR features the default model's rankers were trained on.

Run: ``nice -n 10 .venv/bin/python benchmarks/research_osr_features.py --out WORK/osr_features.npz``
(``--osr DIR``, default ``../shared/data/osr``; ``--copies K``, default 3 as the default model).

``train-attributes`` keeps these features in memory for one run; the research scripts fit many
ranker variants on the same features, so this script runs the default recipe's first two steps
exactly as :func:`relattr_viz.attributes.train.train_attributes` does (seed 0, the 100-per-category
``train/`` split, K photometric copies of each training image, the ``efficientnet-lite0-bands``
extractor) and writes the arrays to one ``.npz`` (no pickle): ``feats`` (every kept image),
``feats_aug`` (the copies, round after round), ``cats``, ``tr``, ``te``, ``table`` (the M x 8
category orderings), ``names`` (the attribute names).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from relattr_viz.atomic import atomic_write
from relattr_viz.attributes.osr import Orderings
from relattr_viz.attributes.settings import DEFAULT_FEATURES, DEFAULT_TRAIN_PER_CATEGORY, TrainSettings
from relattr_viz.attributes.training_set import image_features, read_training_images
from relattr_viz.features import get_extractor

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--osr", type=Path, default=SHARED / "osr" / "gray_15scene")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--copies", type=int, default=TrainSettings().augment_copies)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if not args.osr.is_dir():
        raise SystemExit(f"{args.osr}: no OSR folder (see ../shared/README.md)")
    t0 = time.perf_counter()
    s = TrainSettings(augment_copies=args.copies)
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)
    images = read_training_images(args.osr, rng, DEFAULT_TRAIN_PER_CATEGORY, None, None)
    ext = get_extractor(DEFAULT_FEATURES, device="cpu")
    feats, feats_aug = image_features(ext, images, s, rng, None)
    orderings = Orderings.default()
    with atomic_write(args.out, force=True) as fh:
        np.savez(
            fh,
            feats=feats.astype(np.float32),
            feats_aug=feats_aug.astype(np.float32),
            cats=images.cats,
            tr=images.tr,
            te=images.te,
            table=orderings.table,
            names=np.array(orderings.attribute_names),
            copies=np.int64(args.copies),
        )
    print(
        f"OSR features: {feats.shape[0]} images ({images.tr.size} train, {images.te.size} held out), "
        f"{feats_aug.shape[0]} copies, dim {feats.shape[1]}; {time.perf_counter() - t0:.0f} s -> {args.out}"
    )


if __name__ == "__main__":
    main()
