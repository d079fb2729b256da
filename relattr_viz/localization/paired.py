"""Paired comparisons of two methods over the same trials (or queries): is a gap real or noise?

Two methods scored on the same trials differ trial by trial; their paired differences
``d_t = a_t - b_t`` are what a gap is made of. Each comparison reports

- the mean difference ``mean(d)``;
- its 95 % interval: the 2.5 and 97.5 percentiles of the mean over ``resamples`` bootstrap
  resamples of the units (trials, or queries) with replacement, drawn by one
  ``numpy.random.Generator(seed)`` (Efron's percentile interval; seeded, so identical on any
  machine);
- the share of units won, tied and lost by the first method (``|d| <= 1e-12`` is a tie).

The headline pairs (:func:`headline_pairs`) are those the equal-bytes question asks: BRS against
every code at BRS's size, RRS against every code at RRS's size, and each of those against chance.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any
from zlib import crc32

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.localization.methods import Kind, method_spec

if TYPE_CHECKING:
    from relattr_viz.localization.results import LocalizationResults
    from relattr_viz.localization.wholedb import WholeDatabaseResults

__all__ = [
    "PairedComparison",
    "class_protocol_pairs",
    "compare_pairs",
    "headline_pairs",
    "paired_comparison",
    "whole_database_pairs",
]

#: bootstrap resamples of a paired comparison over trials (at most 100,000 x a few hundred draws)
RESAMPLES = 10_000
#: over queries (30,000 on an NCLT session: 1,000 resamples keep a pair under a second)
QUERY_RESAMPLES = 1_000
#: a difference at most this large is a tie
TIE = 1e-12
_CHUNK_CELLS = 4_000_000  # resamples x units drawn at once (32 MB of indices)


@dataclass(frozen=True)
class PairedComparison:
    """``first`` against ``second`` on ``metric`` over ``n`` paired units (module doc)."""

    first: str
    second: str
    metric: str
    unit: str  # "trials" or "queries"
    n: int
    mean_difference: float
    ci95: tuple[float, float]
    won: float
    tied: float
    lost: float
    #: ``second`` was fit on the evaluated database (a ``-map`` code): an upper reference, never a verdict
    reference: bool = False

    @property
    def verdict(self) -> str:
        """``first > second``, ``first < second`` where the interval excludes 0, else ``within noise``;
        ``no verdict (map fit)`` against a :attr:`reference`."""
        if self.reference:
            return "no verdict (map fit)"
        lo, hi = self.ci95
        if lo > 0:
            return f"{self.first} > {self.second}"
        if hi < 0:
            return f"{self.first} < {self.second}"
        return "within noise"

    def to_dict(self) -> dict[str, Any]:
        return {
            "first": self.first,
            "second": self.second,
            "metric": self.metric,
            "unit": self.unit,
            "n": self.n,
            "mean_difference": self.mean_difference,
            "ci95": list(self.ci95),
            "won": self.won,
            "tied": self.tied,
            "lost": self.lost,
            "second_fit_on_evaluated_database": self.reference,
            "verdict": self.verdict,
        }


def _bootstrap_means(d: npt.NDArray[np.float64], resamples: int, seed: list[int]) -> npt.NDArray[np.float64]:
    rng = np.random.default_rng(seed)
    n = d.size
    step = max(1, _CHUNK_CELLS // n)
    means = np.empty(resamples, dtype=np.float64)
    for start in range(0, resamples, step):
        stop = min(resamples, start + step)
        idx = rng.integers(0, n, size=(stop - start, n))
        means[start:stop] = d[idx].mean(axis=1)
    return means


def paired_comparison(
    first: str,
    second: str,
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    *,
    metric: str,
    unit: str = "trials",
    seed: int = 0,
    resamples: int = RESAMPLES,
    reference: bool = False,
) -> PairedComparison:
    """``first`` (scores ``a``) against ``second`` (scores ``b``) over the same units (module doc);
    ``reference``: ``second`` was fit on the evaluated database (no verdict).

    Units where either score is NaN are left out; ConfigError when none is left or the two
    arrays differ in length."""
    x = np.asarray(a, dtype=np.float64).reshape(-1)
    y = np.asarray(b, dtype=np.float64).reshape(-1)
    if x.shape != y.shape:
        raise ConfigError(
            f"a paired comparison needs the same units: {x.size} scores of {first}, {y.size} of {second}"
        )
    if resamples < 1:
        raise ConfigError(f"resamples must be >= 1, got {resamples}")
    keep = ~(np.isnan(x) | np.isnan(y))
    d = x[keep] - y[keep]
    if d.size == 0:
        raise ConfigError(f"no {unit} scored by both {first} and {second}")
    # the stream is the seed's and the pair's own, so one pair's interval does not depend on
    # which other pairs were compared, nor in which order
    stream = [seed, crc32(f"{first}\0{second}\0{metric}".encode())]
    means = _bootstrap_means(d, resamples, stream)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return PairedComparison(
        first=first,
        second=second,
        metric=metric,
        unit=unit,
        n=int(d.size),
        mean_difference=float(d.mean()),
        ci95=(float(lo), float(hi)),
        won=float(np.mean(d > TIE)),
        tied=float(np.mean(np.abs(d) <= TIE)),
        lost=float(np.mean(d < -TIE)),
        reference=reference,
    )


def headline_pairs(methods: Sequence[str]) -> list[tuple[str, str]]:
    """The pairs the equal-bytes question asks, among ``methods``: ``brs`` against each code at
    BRS's size, ``rrs`` against each code at RRS's size, then each of those against ``chance``."""
    present = list(dict.fromkeys(methods))
    pairs: list[tuple[str, str]] = []
    against_chance: list[str] = []
    for paper in ("brs", "rrs"):
        if paper not in present:
            continue
        against_chance.append(paper)
        for m in present:
            spec = method_spec(m)
            if spec.kind is Kind.CODE and spec.code is not None and spec.code.size == paper:
                pairs.append((paper, m))
                against_chance.append(m)
    if "chance" in present:
        pairs += [(m, "chance") for m in against_chance]
    return pairs


def compare_pairs(
    per_unit: Mapping[str, npt.ArrayLike],
    pairs: Sequence[tuple[str, str]],
    *,
    metric: str,
    unit: str,
    seed: int,
    resamples: int = RESAMPLES,
    references: Collection[str] = (),
) -> list[PairedComparison]:
    """:func:`paired_comparison` of each pair whose two methods are in ``per_unit`` (each method's
    score per unit); a pair whose second method is in ``references`` (fit on the evaluated
    database) gets no verdict."""
    out = []
    for first, second in pairs:
        if first in per_unit and second in per_unit:
            out.append(
                paired_comparison(
                    first,
                    second,
                    per_unit[first],
                    per_unit[second],
                    metric=metric,
                    unit=unit,
                    seed=seed,
                    resamples=resamples,
                    reference=second in references,
                )
            )
    return out


#: the class protocol's figures that are compared trial by trial
CLASS_METRICS = ("map", "recall_at_1")


def class_protocol_pairs(
    results: LocalizationResults, resamples: int = RESAMPLES, references: Collection[str] = ()
) -> list[PairedComparison]:
    """The headline pairs of a class-protocol run, compared over its trials on mAP and R@1
    (bootstrap seeded by the run's seed); ``references``: methods fit on the evaluated database."""
    methods = results.config.methods
    pairs = headline_pairs(methods)
    out: list[PairedComparison] = []
    for metric in CLASS_METRICS:
        per_trial = {
            m: [getattr(t.metrics[m], metric) for t in results.trials]
            for m in methods
            if all(m in t.metrics for t in results.trials)
        }
        out += compare_pairs(
            per_trial,
            pairs,
            metric=metric,
            unit="trials",
            seed=results.config.seed,
            resamples=resamples,
            references=references,
        )
    return out


def whole_database_pairs(
    whole: WholeDatabaseResults, resamples: int = QUERY_RESAMPLES, references: Collection[str] = ()
) -> list[PairedComparison]:
    """The headline pairs of a whole-database run, compared query by query on each scored query's
    expected Recall@1 (a prototype method's mean over its draws), seeded by the run's seed;
    ``references``: methods fit on the evaluated database."""
    return compare_pairs(
        whole.query_recall_at_1,
        headline_pairs(whole.config.methods),
        metric="metric_recall_at_1",
        unit="queries",
        seed=whole.config.seed,
        resamples=resamples,
        references=references,
    )
