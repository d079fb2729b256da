"""Research (issue 19, item 5), try (a): how the N prototypes are chosen.

Run: ``nice -n 10 .venv/bin/python benchmarks/research_prototypes.py --work WORK``
(``--sets sample,essex3in1,sped,webcams``). It prints one markdown table: every set's mAP +- std
over trials of BRS and RRS of the default model for each prototype choice, beside the 24- and
216-bit PCA-sign codes and chance, all on the trials ``localize`` draws (research_common.SETS).

Choices (all take N = 8 database images of the trial's sampled cells; only the choice differs):

- ``random``: the paper's (one random database image per sampled cell, as ``localize``);
- ``medoid``: one per sampled cell, the cell's medoid in attribute-score space (L1);
- ``spread-cell``: one per sampled cell, chosen to spread the database over the ranks: coordinate
  ascent on the sum over attributes of the entropy of the database's BRS rank histogram;
- ``spread``: any N database images of the trial, greedy forward selection on the same entropy.

No labels are used by ``medoid`` and ``spread`` beyond the cells the trial samples (as ``random``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import numpy.typing as npt
from research_common import (
    F32,
    I64,
    SETS,
    TrialView,
    brs_bits,
    brs_method,
    chance,
    hamming_method,
    load_set,
    pca_sign_bits,
    print_table,
    score,
    trial_views,
)


def _entropy_of_bins(bins: npt.NDArray[np.int64], n_bins: int) -> npt.NDArray[np.float64]:
    """Sum over attributes of the entropy of the bin histogram; ``bins`` is ``(..., D, M)``."""
    onehot = bins[..., None] == np.arange(n_bins)  # (..., D, M, K)
    p = onehot.mean(axis=-3)  # (..., M, K)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -np.where(p > 0, p * np.log2(p), 0.0)
    out: npt.NDArray[np.float64] = h.sum(axis=(-1, -2))
    return out


def spread_greedy(scores: F32, n: int) -> I64:
    """N rows of ``scores`` (D, M) chosen greedily to maximise the summed rank entropy."""
    d = scores.shape[0]
    above = (scores[:, None, :] > scores[None, :, :]).astype(np.int64)  # [c, x, j]: c above x
    bins = np.zeros((d, scores.shape[1]), dtype=np.int64)
    chosen: list[int] = []
    for _ in range(n):
        h = _entropy_of_bins(bins[None] + above, n + 1)
        h[chosen] = -np.inf
        c = int(np.argmax(h))
        chosen.append(c)
        bins += above[c]
    return np.asarray(chosen, dtype=np.int64)


def spread_per_cell(scores: F32, cls: I64, cells: tuple[int, ...], sweeps: int = 2) -> I64:
    """One row per cell (in ``cells`` order), coordinate ascent on the summed rank entropy."""
    above = (scores[:, None, :] > scores[None, :, :]).astype(np.int64)
    members = [np.nonzero(cls == c)[0] for c in cells]
    pick = [int(m[0]) for m in members]
    for _ in range(sweeps):
        for k, m in enumerate(members):
            rest = sum(above[p] for i, p in enumerate(pick) if i != k)
            h = _entropy_of_bins(rest[None] + above[m], len(cells) + 1)
            pick[k] = int(m[int(np.argmax(h))])
    return np.asarray(pick, dtype=np.int64)


def medoid_per_cell(scores: F32, cls: I64, cells: tuple[int, ...]) -> I64:
    out = []
    for c in cells:
        m = np.nonzero(cls == c)[0]
        s = scores[m]
        cost = np.abs(s[:, None, :] - s[None, :, :]).sum(axis=(1, 2))
        out.append(int(m[int(np.argmin(cost))]))
    return np.asarray(out, dtype=np.int64)


def chooser(kind: str, db_scores: F32, n: int):  # type: ignore[no-untyped-def]
    def choose(v: TrialView) -> I64:
        s = db_scores[v.db_idx]
        if kind == "medoid":
            local = medoid_per_cell(s, v.db_cls, v.sample.cells)
        elif kind == "spread-cell":
            local = spread_per_cell(s, v.db_cls, v.sample.cells)
        elif kind == "spread":
            local = spread_greedy(s, n)
        else:
            raise ValueError(kind)
        return v.db_idx[local]

    return choose


CHOICES = ("random", "medoid", "spread-cell", "spread")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--sets", default=",".join(SETS))
    args = ap.parse_args()
    sets = args.sets.split(",")
    rows: dict[str, dict[str, tuple[float, float]]] = {}
    t0 = time.perf_counter()
    for name in sets:
        data = load_set(args.work, name)
        views = trial_views(data)
        dbs = np.asarray(data.db.scores, dtype=np.float32)
        qs = np.asarray(data.q.scores, dtype=np.float32)
        m, n = dbs.shape[1], data.config.prototypes
        for kind in CHOICES:
            protos = None if kind == "random" else chooser(kind, dbs, n)
            for method in ("brs", "rrs"):
                rows.setdefault(f"{method}, {kind} prototypes", {})[name] = score(
                    views, brs_method(dbs, qs, protos, method)
                )
        for bits in (24, 216):
            db_b, q_b = pca_sign_bits(data.db_feats, data.q_feats, bits)
            rows.setdefault(f"PCA sign {bits} bits (fit on database)", {})[name] = score(
                views, hamming_method(db_b, q_b)
            )
        rows.setdefault("chance", {})[name] = (chance(views), 0.0)
        print(
            f"  {name}: {len(views)} trials, M = {m}, N = {n}, {time.perf_counter() - t0:.0f} s", flush=True
        )
    b3, _ = brs_bits(6, 8)
    sizes = {
        "brs": str(b3),
        "rrs": str((6 * 9 + 1) // 2),
        "PCA sign 24": "3",
        "PCA sign 216": "27",
        "chance": "0",
    }
    table = [(k, next(v for p, v in sizes.items() if k.startswith(p)), figs) for k, figs in rows.items()]
    print_table("try (a): prototype choice, default model (mAP +- std over trials)", table, sets)


if __name__ == "__main__":
    main()
