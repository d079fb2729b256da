"""The compression frontier: how much localization each number of bytes per image keeps.

Every point is one method at one descriptor size, scored with both protocols on the same two
sessions: the paper's class protocol (mAP, mean and std over its trials) and the whole-database
protocol (Recall@1 within the positive radius, mean and std over prototype draws; see
:mod:`~relattr_viz.localization.wholedb`). The series:

=================  =====================================================================  ===========
series             points                                                                 bytes
=================  =====================================================================  ===========
``brs``            the paper's BRS at N = 2..15 prototypes                               ceil(M/2)
``rrs``            the paper's RRS at N = 2..15 (its size grows with N)                   ceil(M(N+1)/2)
``<scheme> (map)`` PCA-sign, ITQ and PQ codes of the feature, fit on the database         1..64
                   session, at each size of ``code_bytes`` (sized code methods
                   ``<scheme>-<b>B-map``)
``<scheme> (osr)`` the same fit on the OSR training images, at the sizes the model file   as stored
                   stores
``<scheme> (session)`` the same fit on another converted session (``--fit-session``), at   1..64
                   each size of ``code_bytes``: disjoint from both evaluated sessions
``abs-brs/-rrs``   the absolute-attribute counterparts at the run's N                     ceil(K/2), ...
``nn-feature``     the full feature at float16 and at int8                                2 D, D
``chance``         a random ranking (0 bytes: drawn as a line)                            0
``ext-<name>``     an imported descriptor (``DescriptorSet.external``): exact L2 on its   its own
                   vectors, and ``ext-<name> <scheme> (map)``, its PCA-sign, ITQ and PQ
                   codes fit on the database at each size of ``code_bytes``
=================  =====================================================================  ===========

Runs: one class-protocol run and one whole-database run hold every method at the run's N (so
those methods share their trials and draws exactly); each other N adds one run of each for
``brs`` and ``rrs``. Trials at another N are drawn from the same seed, but the draws of cells and
prototypes interleave, so they are other trials than at the run's N. A code size whose scheme
needs more principal components than the feature has dimensions is left out and named in
``skipped``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from relattr_viz.errors import ConfigError
from relattr_viz.localization.config import ProtocolConfig
from relattr_viz.localization.frontier_plan import WorkMeter, check_frontier_draws, run_works
from relattr_viz.localization.frontier_types import FrontierConfig, FrontierPoint, FrontierResults
from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet
from relattr_viz.localization.methods import method_spec
from relattr_viz.localization.run import run_protocol
from relattr_viz.localization.side_info import side_information
from relattr_viz.localization.wholedb import run_whole_database
from relattr_viz.positive_kinds import RADIUS
from relattr_viz.progress import Progress

if TYPE_CHECKING:
    from relattr_viz.codes import CodeFits
    from relattr_viz.localization.codebook import CodeBook
    from relattr_viz.localization.results import LocalizationResults
    from relattr_viz.localization.wholedb import WholeDatabaseResults

__all__ = ["session_code_sizes", "sweep_frontier"]

#: the schemes of the code series, in drawing order
SCHEMES: tuple[str, ...] = ("pca-sign", "itq", "pq")
#: the fixed-size methods scored at the run's N
FIXED_METHODS: tuple[str, ...] = ("abs-brs", "abs-rrs", "nn-feature", "nn-feature-int8")


@dataclass(frozen=True)
class _Job:
    prototypes: int
    methods: tuple[str, ...]


def _code_methods(
    config: FrontierConfig,
    dim: int,
    code_fits: CodeFits | None,
    session_fits: CodeFits | None = None,
    database: DescriptorSet | None = None,
) -> tuple[list[str], list[str]]:
    """The sized code methods of the sweep, then the imported descriptors' methods of
    ``database`` (:func:`_external_methods`), and the sizes left out (with why)."""
    from relattr_viz.codes import Scheme, pca_dims

    methods, skipped = [], []
    stored: list[tuple[str, int]] = []
    if config.osr and code_fits is not None:
        stored = [(s.value, b) for s, b in code_fits.fits]
    session = sorted((s.value, b) for s, b in session_fits.fits) if session_fits is not None else []
    for scheme in SCHEMES:
        for b in config.code_bytes:
            need = pca_dims(Scheme(scheme), b)
            if need > dim:
                skipped.append(f"{scheme}-{b}B-map: needs {need} components, the feature has {dim}")
                continue
            methods.append(f"{scheme}-{b}B-map")
        methods.extend(f"{scheme}-{b}B-osr" for s, b in sorted(stored, key=lambda t: t[1]) if s == scheme)
        methods.extend(
            f"{scheme}-{b}B-session" for s, b in sorted(session, key=lambda t: t[1]) if s == scheme
        )
    if database is not None:
        ext, ext_skipped = _external_methods(config, database)
        methods, skipped = [*methods, *ext], [*skipped, *ext_skipped]
    return methods, skipped


def _external_methods(config: FrontierConfig, database: DescriptorSet) -> tuple[list[str], list[str]]:
    """Each imported descriptor's point and its sized ``-map`` codes, and the sizes left out."""
    from relattr_viz.codes import Scheme, pca_dims

    methods, skipped = [], []
    for source, vectors in (database.external or {}).items():
        dim = int(np.asarray(vectors).shape[1])
        methods.append(f"ext-{source}")
        for scheme in SCHEMES:
            for b in config.code_bytes:
                name = f"ext-{source}-{scheme}-{b}B-map"
                need = pca_dims(Scheme(scheme), b)
                if need > dim:
                    skipped.append(f"{name}: needs {need} components, ext-{source} has {dim}")
                else:
                    methods.append(name)
    return methods, skipped


def session_code_sizes(config: FrontierConfig, dim: int) -> list[tuple[str, int]]:
    """The ``(scheme, bytes)`` a ``--fit-session`` fits for the sweep: every scheme at every
    size of ``config.code_bytes`` that ``dim``-D features allow."""
    from relattr_viz.codes import Scheme, pca_dims

    return [(s, b) for s in SCHEMES for b in config.code_bytes if pca_dims(Scheme(s), b) <= dim]


def _jobs(config: FrontierConfig, codes: list[str], absolute: bool) -> list[_Job]:
    """One job at the run's N with the fixed-size methods and the codes (and BRS and RRS when N
    is in the range), then BRS and RRS at every other N of the range."""
    n0 = config.protocol.prototypes
    paper = ("brs", "rrs") if n0 in config.prototype_range else ()
    fixed = tuple(m for m in FIXED_METHODS if absolute or not m.startswith("abs-"))
    jobs = [_Job(n0, (*paper, *fixed, *codes, "chance"))]
    jobs.extend(_Job(n, ("brs", "rrs")) for n in config.prototype_range if n != n0)
    return jobs


def _series_of(method: str) -> str:
    spec = method_spec(method)
    if spec.source is not None:
        return f"ext-{spec.source}" if spec.code is None else f"ext-{spec.source} {spec.code.scheme} (map)"
    if spec.code is not None and spec.code.size.isdigit():
        return f"{spec.code.scheme} ({spec.code.fit})"
    return {"nn-feature-int8": "nn-feature", "abs-rrs": "abs-brs/abs-rrs", "abs-brs": "abs-brs/abs-rrs"}.get(
        method, method
    )


def _whole_r1(whole: WholeDatabaseResults | None, method: str) -> tuple[float | None, float | None]:
    if whole is None:
        return None, None
    s = whole.summary[method]
    return float(s["mean"]["metric_recall_at_1"]), float(s["std"]["metric_recall_at_1"])


@dataclass
class _Sweep:
    """The runs of a sweep on two sessions: each job's class-protocol run, then (unless the
    config leaves it out) its whole-database run on the same code book, metered by their work."""

    database: DescriptorSet
    queries: DescriptorSet
    config: FrontierConfig
    context_strengths: ContextStrengths | None
    code_fits: CodeFits | None
    session_fits: CodeFits | None
    workers: int | None
    meter: WorkMeter
    fit_progress: Progress | None = None
    runs: int = 0

    def _fitted(self, job: _Job, proto: ProtocolConfig) -> CodeBook | None:
        """The code book of ``job`` with every code fit and encoded, one code at a time, counted
        on ``fit_progress`` (the fits are most of the first run's time); None when it has none."""
        from relattr_viz.localization.codebook import CodeBook
        from relattr_viz.localization.methods import Kind

        specs = [method_spec(m) for m in job.methods if method_spec(m).kind is Kind.CODE]
        if not specs:
            return None
        book = CodeBook(
            self.database,
            self.queries,
            job.prototypes,
            proto.seed,
            self.code_fits,
            job.methods,
            session=self.session_fits,
        )
        book.check()
        report = self.fit_progress or (lambda _d, _t: None)
        report(0, len(specs))
        for i, spec in enumerate(specs):
            book.encoded(spec)
            report(i + 1, len(specs))
        return book

    def _next(self) -> tuple[int, Progress]:
        self.runs += 1
        return self.runs - 1, self.meter.part(self.runs - 1)

    def run(self, job: _Job) -> tuple[LocalizationResults, WholeDatabaseResults | None]:
        proto = replace(self.config.protocol, prototypes=job.prototypes, methods=job.methods)
        book = self._fitted(job, proto)
        if self.runs == 0:
            self.meter.start()  # the scoring's clock starts after the fits (their own bar)
        index, part = self._next()
        cls = run_protocol(
            self.database,
            self.queries,
            proto,
            context_strengths=self.context_strengths,
            progress=part,
            code_fits=self.code_fits,
            session_fits=self.session_fits,
            workers=self.workers,
            codebook=book,
        )
        self.meter.finished(index)
        if self.config.whole is None:
            return cls, None
        index, part = self._next()
        whole = run_whole_database(
            self.database,
            self.queries,
            proto,
            self.config.whole,
            context_strengths=self.context_strengths,
            progress=part,
            workers=self.workers,
            codes=cls.codebook,
        )
        self.meter.finished(index)
        return cls, whole


def _point(
    job: _Job, method: str, summary: dict[str, Any], whole: WholeDatabaseResults | None, side: dict[str, Any]
) -> FrontierPoint:
    """``method``'s point of ``job``: its bytes, side information (``side``: its
    :func:`~relattr_viz.localization.side_info.side_information`) and both protocols' figures."""
    r1, r1_std = _whole_r1(whole, method)
    return FrontierPoint(
        series=_series_of(method),
        method=method,
        prototypes=job.prototypes,
        nbytes=int(summary[method]["bytes_per_descriptor"]),
        class_map=float(summary[method]["map_mean"]),
        class_map_std=float(summary[method]["map_std"]),
        whole_r1=r1,
        whole_r1_std=r1_std,
        side_bytes=int(side["side_bytes"]),
        bytes_per_image=float(side["bytes_per_image"]),
        fit_on_evaluated=bool(side["transductive"]),
    )


def sweep_frontier(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: FrontierConfig | None = None,
    *,
    context_strengths: ContextStrengths | None = None,
    code_fits: CodeFits | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
    fit_progress: Progress | None = None,
    session_fits: CodeFits | None = None,
    model_parts: Mapping[str, int] | None = None,
) -> FrontierResults:
    """Score every point of the frontier (module doc). Every N is drawn first, before any run
    (:func:`~relattr_viz.localization.frontier_plan.check_frontier_draws`); ``progress(done,
    total)`` counts shares of the scoring work (query x database pairs), from the start;
    ``fit_progress(done, total)`` counts the codes fit (and encoded) before the first run.
    ``session_fits`` (``--fit-session``'s) add the ``<scheme>-<b>B-session`` series;
    ``model_parts`` (``AttributeModel.part_bytes``) count the model heads in the side information."""
    config = config or FrontierConfig()
    if database.features is None or queries.features is None:
        raise ConfigError(
            "the frontier needs the feature vectors in both sessions (convert with descriptors)"
        )
    dim = int(np.asarray(database.features).shape[1])
    codes, skipped = _code_methods(config, dim, code_fits, session_fits, database)
    jobs = _jobs(config, codes, database.absolute is not None and queries.absolute is not None)
    drawn = check_frontier_draws(
        database, queries, config.protocol, config.prototype_range, config.whole is not None
    )
    report: Progress = progress or (lambda _d, _t: None)
    draws = None if config.whole is None else config.whole.draws
    works = run_works(
        database, queries, config.protocol, draws, [(j.prototypes, j.methods) for j in jobs], drawn
    )
    meter = WorkMeter(report, works)
    sweep = _Sweep(
        database, queries, config, context_strengths, code_fits, session_fits, workers, meter, fit_progress
    )
    return _run_jobs(sweep, jobs, tuple(skipped), model_parts)


def _run_jobs(
    sweep: _Sweep, jobs: list[_Job], skipped: tuple[str, ...], model_parts: Mapping[str, int] | None
) -> FrontierResults:
    """Run every job of the sweep; its points with their side information, chance apart."""
    points: list[FrontierPoint] = []
    chance_map, chance_r1 = math.nan, None
    code_info: dict[str, dict[str, Any]] = {}
    positives = RADIUS
    for job in jobs:
        cls, whole = sweep.run(job)
        code_info.update({m: d for m, d in cls.codes.items() if m in job.methods})
        positives = positives if whole is None else whole.positives
        sizes = {m: s["bytes_per_descriptor"] for m, s in cls.summary.items()}
        side = side_information(
            job.methods,
            sweep.database,
            cls.codebook,
            sizes,
            context_aware=cls.context_aware,
            model=model_parts,
        )
        for m in job.methods:
            if m == "chance":
                chance_map, chance_r1 = float(cls.summary[m]["map_mean"]), _whole_r1(whole, m)[0]
            else:
                points.append(_point(job, m, cls.summary, whole, side[m]))
    return FrontierResults(
        config=sweep.config,
        points=tuple(points),
        chance_map=chance_map,
        chance_r1=chance_r1,
        skipped=skipped,
        codes=code_info,
        positives=positives,
    )
