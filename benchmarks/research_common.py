"""Research (issue 19, item 5): the shared harness of the ``research_*.py`` scripts.

The sets are converted once with the project's own ``convert`` (see ``docs/research.md`` for the
commands) into ``WORK/<set>/db.mcap`` and ``WORK/<set>/q.mcap``; the sample's MCAPs are the
demo's (``WORK/demo/``). Every try is scored on the trials that ``localize`` draws
(:func:`relattr_viz.localization.sampling.sample_trials` with the same seed), with the project's
tie-aware average precision, so a try, the paper's random prototypes and the equal-bytes
PCA-sign codes are compared on identical trials.

- BRS and RRS are computed from per-image scores exactly as the project does it for a per-image
  ranker (:func:`~relattr_viz.descriptors.pointwise_strengths`, :func:`~relattr_viz.descriptors.rank_matrix`
  and the packed 4-bit scan :func:`~relattr_viz.descriptors.rank_l1_distances`);
- the PCA-sign baseline: PCA fit on the database session's features (no labels), the sign of the
  first ``bits`` projections, Hamming distance.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.descriptors import bytes_per_code, pointwise_strengths, rank_l1_distances, rank_matrix
from relattr_viz.localization import ProtocolConfig
from relattr_viz.localization.inputs import DescriptorSet
from relattr_viz.localization.metrics import average_precision, chance_average_precision
from relattr_viz.localization.sampling import TrialSample, sample_trials
from relattr_viz.runs.sessions import load_session

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
B = npt.NDArray[np.bool_]

#: set name -> (MCAP folder under WORK, trials, seed): the issue's protocol
SETS: dict[str, tuple[str, int, int]] = {
    "sample": ("demo", 100, 0),
    "essex3in1": ("essex3in1", 50, 1),
    "sped": ("sped", 50, 1),
    "webcams": ("webcams", 50, 1),
}


@dataclass
class PlaceData:
    """One set's two sessions and the trials ``localize`` draws on it."""

    name: str
    db: DescriptorSet
    q: DescriptorSet
    trials: list[TrialSample]
    config: ProtocolConfig

    @property
    def db_feats(self) -> F32:
        assert self.db.features is not None
        return np.asarray(self.db.features, dtype=np.float32)

    @property
    def q_feats(self) -> F32:
        assert self.q.features is not None
        return np.asarray(self.q.features, dtype=np.float32)


def _mcaps(work: Path, name: str) -> tuple[Path, Path]:
    folder, _, _ = SETS[name]
    if name == "sample":  # the demo's sessions: the first date is the database
        from relattr_viz.sample.generate import SAMPLE_DATES

        return work / folder / f"{SAMPLE_DATES[0]}.mcap", work / folder / f"{SAMPLE_DATES[1]}.mcap"
    return work / folder / "db.mcap", work / folder / "q.mcap"


def load_set(work: Path, name: str) -> PlaceData:
    db_path, q_path = _mcaps(work, name)
    for p in (db_path, q_path):
        if not p.is_file():
            raise SystemExit(f"{p}: not converted yet (see docs/research.md for the convert commands)")
    _, trials, seed = SETS[name]
    config = ProtocolConfig(trials=trials, seed=seed)
    db = load_session(db_path).descriptors
    q = load_session(q_path).descriptors
    return PlaceData(name, db, q, sample_trials(db, q, config), config)


# ---------------------------------------------------------------- codes and distances


def pca_sign_bits(db_feats: F32, q_feats: F32, bits: int) -> tuple[B, B]:
    """Sign bits of the first ``bits`` principal components, PCA fit on the database features."""
    x = db_feats.astype(np.float64)
    mean = x.mean(axis=0)
    # the right singular vectors of the centred database: its principal axes
    _, _, vt = np.linalg.svd(x - mean, full_matrices=False)
    axes = vt[:bits].T
    return (x - mean) @ axes > 0, (q_feats.astype(np.float64) - mean) @ axes > 0


def hamming(q_bits: B, db_bits: B) -> I64:
    """``(Q, D)`` Hamming distances of boolean codes (small arrays: a broadcast compare)."""
    out: I64 = (q_bits[:, None, :] != db_bits[None, :, :]).sum(axis=2).astype(np.int64)
    return out


def brs_ranks(scores: F32 | F64, proto_scores: F32 | F64) -> npt.NDArray[np.uint8]:
    """``(B, M, N+1)`` rank matrices of images with per-image ``scores`` against the prototypes."""
    out: npt.NDArray[np.uint8] = np.asarray(rank_matrix(pointwise_strengths(scores, proto_scores)), np.uint8)
    return out


def brs_distances(rq: npt.NDArray[np.uint8], rd: npt.NDArray[np.uint8]) -> I64:
    """BRS: L1 over the query column of the rank matrices (the packed 4-bit scan)."""
    out: I64 = np.asarray(rank_l1_distances(rq[:, :, 0], rd[:, :, 0]), dtype=np.int64)
    return out


def rrs_distances(rq: npt.NDArray[np.uint8], rd: npt.NDArray[np.uint8]) -> I64:
    """RRS (the paper's equation): L1 over the whole rank matrices."""
    out: I64 = np.asarray(
        rank_l1_distances(rq.reshape(rq.shape[0], -1), rd.reshape(rd.shape[0], -1)), dtype=np.int64
    )
    return out


def brs_bits(m: int, n: int) -> tuple[int, int]:
    """(bytes as the project packs BRS: 4-bit ranks; bits at the least whole bits per rank)."""
    return bytes_per_code(m), m * int(np.ceil(np.log2(n + 1)))


# ---------------------------------------------------------------- trials and scores


@dataclass(frozen=True)
class TrialView:
    """The rows of one trial and its relevance matrix."""

    sample: TrialSample
    db_idx: I64
    q_idx: I64
    db_cls: I64
    q_cls: I64
    relevant: B
    chance: float


def trial_views(data: PlaceData) -> list[TrialView]:
    dc = np.asarray(data.db.classes, dtype=np.int64)
    qc = np.asarray(data.q.classes, dtype=np.int64)
    out = []
    for t in data.trials:
        cells = np.asarray(t.cells, dtype=np.int64)
        di = np.nonzero(np.isin(dc, cells))[0]
        qi = np.nonzero(np.isin(qc, cells))[0]
        rel = qc[qi][:, None] == dc[di][None, :]
        chance = float(np.mean(chance_average_precision(rel.sum(axis=1), np.full(qi.size, di.size))))
        out.append(TrialView(t, di, qi, dc[di], qc[qi], rel, chance))
    return out


def trial_map(dist: npt.NDArray[Any], view: TrialView) -> float:
    return float(np.mean(average_precision(dist, view.relevant)))


#: a method: (trial view) -> (Q, D) distances
Method = Callable[[TrialView], npt.NDArray[Any]]


def score(views: Sequence[TrialView], method: Method) -> tuple[float, float]:
    """Mean and std (ddof 1) over trials of the trial mAP."""
    maps = np.array([trial_map(method(v), v) for v in views])
    return float(maps.mean()), float(maps.std(ddof=1)) if maps.size > 1 else 0.0


def chance(views: Sequence[TrialView]) -> float:
    return float(np.mean([v.chance for v in views]))


def brs_method(
    db_scores: F32 | F64,
    q_scores: F32 | F64,
    prototypes: Callable[[TrialView], I64] | None = None,
    kind: str = "brs",
) -> Method:
    """BRS or RRS on per-image scores; prototypes = the paper's random ones unless given."""

    def run(v: TrialView) -> I64:
        protos = np.asarray(v.sample.prototypes, dtype=np.int64) if prototypes is None else prototypes(v)
        ps = db_scores[protos]
        rd = brs_ranks(db_scores[v.db_idx], ps)
        rq = brs_ranks(q_scores[v.q_idx], ps)
        return brs_distances(rq, rd) if kind == "brs" else rrs_distances(rq, rd)

    return run


def hamming_method(db_bits: B, q_bits: B) -> Method:
    def run(v: TrialView) -> I64:
        return hamming(q_bits[v.q_idx], db_bits[v.db_idx])

    return run


def fmt(mean_std: tuple[float, float]) -> str:
    return f"{mean_std[0]:.3f} +- {mean_std[1]:.3f}"


def print_table(
    title: str, rows: list[tuple[str, str, dict[str, tuple[float, float]]]], sets: list[str]
) -> None:
    """Rows of (name, bytes, {set: (mean, std)}) as a markdown table."""
    print(f"\n{title}\n")
    print("| try | bytes | " + " | ".join(sets) + " |")
    print("|---|---:|" + "---:|" * len(sets))
    for name, size, figs in rows:
        cells = [fmt(figs[s]) if s in figs else "" for s in sets]
        print(f"| {name} | {size} | " + " | ".join(cells) + " |")
