"""Research (issue 19, item 5), tries (b) and (c): other rankers, and more of them, from OSR's orderings.

Run (after ``research_osr_features.py``): ``nice -n 10 .venv/bin/python
benchmarks/research_rankers.py --work WORK --osr-features WORK/osr_features.npz``
(``--sets``, ``--steps``). It trains every ranker variant on the cached OSR features (the default
model's backbone features of the 800 training images and their 3 photometric copies), applies it
to the features stored in the converted MCAPs (the same backbone), and prints mAP +- std over
the trials ``localize`` draws of BRS / RRS with the paper's random prototypes, beside the
PCA-sign code of the same bits, and each ranker's held-out OSR pairwise accuracy.

Every variant is the paper's descriptor: M per-image relative-attribute rankers trained on the
OSR category orderings, N prototypes drawn at random, BRS and RRS as defined. Variants:

- ``shipped``: the default model's scores as stored in the MCAPs (control);
- ``refit``: the default recipe (RankNet, 256 GELU hidden units, L2 1e-3, the photometric copies)
  trained here with minibatches of pairs (control for the tries below: same trainer);
- (b) ``stable-L``: ``refit`` plus a rank-stability loss: ``L`` x the mean squared difference of
  every attribute's score between an image and its photometric copies, in units of the batch's
  score variance, so that the light and the camera move an image less across the prototypes;
- (c) ``bands``: M = 18: the 6 attributes ranked separately on the top, middle and bottom band of
  the features (sky, horizon, ground): 9 bytes at 4 bits a rank;
- (c) ``seeds``: M = 12: 2 ``refit`` rankers of different seeds (6 bytes);
- (c) ``refit+bands``: M = 24 (12 bytes);
- (c) at 3 bytes' bits: M = 12 (``refit`` + ``stable-1``) with N = 3 prototypes
  (2-bit ranks, 24 bits if packed at 2 bits; the project's 4-bit packing makes it 6 bytes),
  M = 24 with N = 1 (1-bit ranks: 24 bits; 12 bytes packed at 4 bits).

Diagnostics, outside the paper's definitions, to locate the gap: BRS whose "attributes" are the
database's first M principal components (is it the attributes or the rank quantisation?), and
the real-valued L1 of the M scores (the information the attributes hold before ranking).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from research_common import (
    F32,
    I64,
    SETS,
    PlaceData,
    TrialView,
    brs_method,
    chance,
    hamming_method,
    load_set,
    pca_sign_bits,
    print_table,
    score,
    trial_views,
)

from relattr_viz.atomic import atomic_write
from relattr_viz.attributes.rankers import LinearRanker, pair_differences, ranknet_loss, stronger_pairs


@dataclass
class Osr:
    feats: F32  # every kept image
    feats_aug: F32  # copies, round after round
    cats: I64
    tr: I64
    te: I64
    table: I64  # (M, 8)
    copies: int


def load_osr(path: Path) -> Osr:
    with np.load(path, allow_pickle=False) as z:
        return Osr(z["feats"], z["feats_aug"], z["cats"], z["tr"], z["te"], z["table"], int(z["copies"]))


@dataclass
class Heads:
    """Standardisation + one LinearRanker on a column subset of the features."""

    columns: npt.NDArray[np.intp] | slice
    mean: torch.Tensor
    std: torch.Tensor
    net: LinearRanker

    def scores(self, feats: F32) -> F32:
        x = torch.from_numpy(np.ascontiguousarray(feats[:, self.columns], dtype=np.float32))
        with torch.inference_mode():
            out = self.net((x - self.mean) / self.std).numpy()
        return np.asarray(out, dtype=np.float32)


def train_ranker(
    osr: Osr,
    columns: npt.NDArray[np.intp] | slice,
    seed: int,
    stability: float = 0.0,
    steps: int = 250,
    batch: int = 384,
    hidden: int = 256,
    lr: float = 1e-3,
    l2: float = 1e-3,
) -> Heads:
    """RankNet on minibatches of the training pool (originals + copies), optional stability loss."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    x_orig = torch.from_numpy(np.ascontiguousarray(osr.feats[osr.tr][:, columns]))
    mean = x_orig.mean(0)
    std = x_orig.std(0).clamp(min=1e-6 * float(x_orig.std()) + 1e-12)
    aug = torch.from_numpy(np.ascontiguousarray(osr.feats_aug[:, columns]))
    z = (torch.cat([x_orig, aug]) - mean) / std
    n_tr = osr.tr.size
    cats = np.tile(osr.cats[osr.tr], 1 + osr.copies)
    strength = torch.from_numpy(osr.table.T[cats].astype(np.float32))
    net = LinearRanker(z.shape[1], osr.table.shape[0], hidden)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    weights = [net.fc.weight] + ([net.hidden_fc.weight] if net.hidden_fc is not None else [])
    for _ in range(steps):
        b = torch.from_numpy(rng.choice(z.shape[0], size=min(batch, z.shape[0]), replace=False))
        mask = stronger_pairs(strength[b]).float()
        w = mask / mask.sum(dim=(0, 1)).clamp(min=1)
        s = net(z[b])
        loss = ranknet_loss(pair_differences(s), w) + l2 * sum((p**2).sum() for p in weights)
        if stability > 0 and osr.copies > 0:
            o = rng.choice(n_tr, size=min(batch // 2, n_tr), replace=False)
            k = rng.integers(1, osr.copies + 1, size=o.size)
            so, sc = net(z[torch.from_numpy(o)]), net(z[torch.from_numpy(o + k * n_tr)])
            var = so.detach().var(dim=0).clamp(min=1e-6)
            loss = loss + stability * (((so - sc) ** 2) / var).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return Heads(columns, mean, std, net)


def osr_accuracy(osr: Osr, heads: list[Heads]) -> float:
    """Mean held-out pairwise accuracy (pairs of different strength, ties 1/2) over attributes."""
    accs = []
    strengths = osr.table.T[osr.cats[osr.te]]  # (n_te, M)
    for h in heads:
        s = h.scores(osr.feats[osr.te])
        for j in range(s.shape[1]):
            a, sj = strengths[:, j], s[:, j]
            hi = a[:, None] > a[None, :]
            d = sj[:, None] - sj[None, :]
            accs.append(float(((d > 0) + 0.5 * (d == 0))[hi].mean()))
    return float(np.mean(accs))


BANDS = [np.arange(b, 5952, 3) for b in range(3)]  # the bands extractor: channel-major, 3 bands


def variants(osr: Osr, steps: int) -> dict[str, list[Heads]]:
    """Every ranker variant: a list of heads whose score columns are stacked (M = 6 x len)."""
    full = slice(None)
    t0 = time.perf_counter()
    out: dict[str, list[Heads]] = {}
    out["refit"] = [train_ranker(osr, full, 0, steps=steps)]
    for lam in (1.0, 10.0):
        out[f"stable-{lam:g}"] = [train_ranker(osr, full, 0, stability=lam, steps=steps)]
    out["bands"] = [train_ranker(osr, cols, 0, steps=steps) for cols in BANDS]
    out["seeds"] = out["refit"] + [train_ranker(osr, full, 1, steps=steps)]
    out["refit+bands"] = out["refit"] + out["bands"]
    print(f"  trained {len(out)} variants in {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def stacked(heads: list[Heads], feats: F32) -> F32:
    return np.concatenate([h.scores(feats) for h in heads], axis=1)


def first_protos(n: int):  # type: ignore[no-untyped-def]
    """The first n of the trial's random prototypes (cells 0..n-1 of the sampled cells)."""

    def choose(v: TrialView) -> I64:
        return np.asarray(v.sample.prototypes[:n], dtype=np.int64)

    return choose


def l1_method(dbs: F32, qs: F32):  # type: ignore[no-untyped-def]
    def run(v: TrialView) -> npt.NDArray[np.float64]:
        a, b = qs[v.q_idx].astype(np.float64), dbs[v.db_idx].astype(np.float64)
        out: npt.NDArray[np.float64] = np.abs(a[:, None, :] - b[None, :, :]).sum(axis=2)
        return out

    return run


def scores_file(work: Path, name: str) -> Path:
    return work / "ranker-scores" / f"{name}.npz"


def save_scores(work: Path, name: str, heads: dict[str, list[Heads]]) -> None:
    """Every variant's scores of one set's two sessions (so sets can be scored in other runs)."""
    data = load_set(work, name)
    arrays = {}
    for k, hs in heads.items():
        arrays[f"{k}.db"] = stacked(hs, data.db_feats)
        arrays[f"{k}.q"] = stacked(hs, data.q_feats)
    out = scores_file(work, name)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(out, force=True) as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]


def evaluate_set(data: PlaceData, work: Path, rows: dict[tuple[str, str], dict[str, Any]]) -> None:
    views = trial_views(data)
    name = data.name
    dbf, qf = data.db_feats, data.q_feats
    pca = {b: pca_sign_bits(dbf, qf, b) for b in (24, 48, 72, 96, 216)}

    def put(label: str, size: str, fig: tuple[float, float]) -> None:
        rows.setdefault((label, size), {})[name] = fig

    shipped = (np.asarray(data.db.scores, np.float32), np.asarray(data.q.scores, np.float32))
    all_scores: dict[str, tuple[F32, F32]] = {"shipped": shipped}
    with np.load(scores_file(work, name), allow_pickle=False) as z:
        for key in z.files:
            if key.endswith(".db"):
                k = key[: -len(".db")]
                all_scores[k] = (z[f"{k}.db"], z[f"{k}.q"])
    for k, (dbs, qs) in all_scores.items():
        m = dbs.shape[1]
        put(f"brs, {k} (M = {m}, N = 8)", f"{(m + 1) // 2}", score(views, brs_method(dbs, qs)))
        if m == 6:
            put(f"rrs, {k} (M = 6, N = 8)", "27", score(views, brs_method(dbs, qs, kind="rrs")))
    # at 24 bits if ranks are packed at their least whole bits
    dbs12 = np.concatenate([all_scores["refit"][0], all_scores["stable-1"][0]], axis=1)
    qs12 = np.concatenate([all_scores["refit"][1], all_scores["stable-1"][1]], axis=1)
    put(
        "brs, refit+stable-1 (M = 12, N = 3; 24 bits at 2 bits a rank)",
        "6",
        score(views, brs_method(dbs12, qs12, first_protos(3))),
    )
    dbs24, qs24 = all_scores["refit+bands"]
    put(
        "brs, refit+bands (M = 24, N = 1; 24 bits at 1 bit a rank)",
        "12",
        score(views, brs_method(dbs24, qs24, first_protos(1))),
    )
    dbs18, qs18 = all_scores["bands"]
    put(
        "brs, bands (M = 18, N = 3; 36 bits at 2 bits a rank)",
        "9",
        score(views, brs_method(dbs18, qs18, first_protos(3))),
    )
    for b, (db_b, q_b) in pca.items():
        put(f"PCA sign {b} bits (fit on database)", f"{b // 8}", score(views, hamming_method(db_b, q_b)))
    # diagnostics, outside the paper's definitions
    x = dbf.astype(np.float64)
    mu = x.mean(axis=0)
    _, _, vt = np.linalg.svd(x - mu, full_matrices=False)
    pdb = ((x - mu) @ vt[:6].T).astype(np.float32)
    pq = ((qf.astype(np.float64) - mu) @ vt[:6].T).astype(np.float32)
    put("diagnostic: brs on the first 6 PCA axes (N = 8)", "3", score(views, brs_method(pdb, pq)))
    put("diagnostic: L1 of the 6 shipped scores (float32)", "24", score(views, l1_method(*shipped)))
    put("chance", "0", (chance(views), 0.0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--osr-features", type=Path, help="from research_osr_features.py (to train)")
    ap.add_argument("--sets", default=",".join(SETS))
    ap.add_argument("--steps", type=int, default=250)
    ap.add_argument("--retrain", action="store_true", help="train again even if scores are cached")
    args = ap.parse_args()
    torch.set_num_threads(2)
    sets = args.sets.split(",")
    if args.retrain or not all(scores_file(args.work, n).is_file() for n in sets):
        osr = load_osr(args.osr_features)
        heads = variants(osr, args.steps)
        print("\nheld-out OSR pairwise accuracy (mean over attributes and heads):")
        for k, hs in heads.items():
            print(f"  {k:14s} {100 * osr_accuracy(osr, hs):.2f} %", flush=True)
        for name in SETS:
            save_scores(args.work, name, heads)
        print(f"  scores of every set cached under {args.work / 'ranker-scores'}", flush=True)
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    t0 = time.perf_counter()
    for name in sets:
        evaluate_set(load_set(args.work, name), args.work, rows)
        print(f"  {name}: {time.perf_counter() - t0:.0f} s", flush=True)
    table = [(label, size, figs) for (label, size), figs in rows.items()]
    print_table("tries (b) and (c): rankers, random prototypes (mAP +- std over trials)", table, sets)


if __name__ == "__main__":
    main()
