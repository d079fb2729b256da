"""One localize run: two converted sessions through the paper's protocol (and the VPR
whole-database protocol beside it) into a :class:`LocalizeRun`."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from relattr_viz.atomic import atomic_write, check_distinct
from relattr_viz.errors import ConfigError, option_flag
from relattr_viz.limits import MAX_SAVED_MATCHES
from relattr_viz.localization import LocalizationResults, ProtocolConfig, run_protocol, twins
from relattr_viz.localization.methods import method_spec
from relattr_viz.localization.paired import PairedComparison, class_protocol_pairs, whole_database_pairs
from relattr_viz.localization.results import Rankings
from relattr_viz.localization.side_info import side_information
from relattr_viz.mcapio.ros2.bag import session_inputs
from relattr_viz.progress import Progress
from relattr_viz.runs.descriptor_files import ExternalSpec
from relattr_viz.runs.external import attach_external, describe_external
from relattr_viz.runs.fit_session import localize_session_codes
from relattr_viz.runs.results import (
    RESULTS_NOTES,
    RESULTS_SCHEMA_VERSION,
    describe_inputs,
    json_ready,
    run_versions,
)
from relattr_viz.runs.sessions import LoadedSession, open_pair

if TYPE_CHECKING:
    from relattr_viz.attributes.model import AttributeModel
    from relattr_viz.localization.codebook import CodeBook
    from relattr_viz.localization.config import WholeDatabaseConfig
    from relattr_viz.localization.inputs import ContextStrengths
    from relattr_viz.localization.wholedb import WholeDatabaseResults

__all__ = ["LocalizeRun", "localize", "run_inputs", "with_external", "write_results"]


@dataclass(frozen=True)
class LocalizeRun:
    database: LoadedSession
    queries: LoadedSession
    model: AttributeModel
    results: LocalizationResults
    started: str = ""  # UTC, ISO 8601
    wall_s: float = 0.0
    command: tuple[str, ...] | None = None
    whole_database: WholeDatabaseResults | None = None  # the VPR protocol, when it was run
    #: per method, each scored query's first whole-database matches (``--save-rankings``, draw 0)
    whole_rankings: dict[str, Rankings] | None = None
    #: per method: code bytes, side information, bytes per image (:mod:`~relattr_viz.localization.side_info`)
    side_information: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: the imported descriptors (``--ext``) as the results file's inputs list them
    external: tuple[dict[str, Any], ...] = ()

    @property
    def same_session(self) -> bool:
        """Whether database and queries are the same file or the same session."""
        db, q = self.database, self.queries
        return db.path.resolve() == q.path.resolve() or (bool(db.session) and db.session == q.session)

    @cached_property
    def paired(self) -> list[PairedComparison]:
        """The headline pairs compared trial by trial in the class protocol
        (:func:`~relattr_viz.localization.paired.class_protocol_pairs`)."""
        return class_protocol_pairs(self.results, references=self.fit_on_evaluated)

    @cached_property
    def whole_paired(self) -> list[PairedComparison]:
        """The headline pairs compared query by query in the whole-database protocol (none when
        it did not run)."""
        if self.whole_database is None:
            return []
        return whole_database_pairs(self.whole_database, references=self.fit_on_evaluated)

    @property
    def fit_on_evaluated(self) -> set[str]:
        """The methods whose codes were fit on the evaluated database (transductive): a paired
        comparison against one of them is a reference, never a verdict."""
        return {m for m, s in self.side_information.items() if s.get("transductive")}

    def to_dict(self) -> dict[str, Any]:
        """The whole results file: what ran, on what, with what, and every figure (JSON-ready)."""
        out: dict[str, Any] = {
            "schema_version": RESULTS_SCHEMA_VERSION,
            "created": self.started,
            "command": list(self.command) if self.command is not None else None,
            "wall_s": round(self.wall_s, 3),
            "versions": run_versions(),
            "inputs": describe_inputs(self.database, self.queries, self.model),
            "notes": dict(RESULTS_NOTES),
        }
        if self.external:
            out["inputs"]["external"] = list(self.external)
        out.update(self.results.to_dict())
        res = self.results
        fold = twins.folded(res.config.methods, res.context_aware)
        out["folded"] = fold  # one summary row per distinct method
        out["summary"] = {m: s for m, s in out["summary"].items() if m not in fold}
        out["side_information"] = {m: s for m, s in self.side_information.items() if m not in fold}
        out["paired"] = {"class_protocol": [c.to_dict() for c in self.paired]}
        if self.whole_database is not None:
            out["paired"]["whole_database"] = [c.to_dict() for c in self.whole_paired]
        out["whole_database"] = None if self.whole_database is None else self.whole_database.to_dict()
        if out["whole_database"] is not None:  # the same folding in the whole-database summary
            whole = out["whole_database"]
            whole["summary"] = {m: s for m, s in whole["summary"].items() if m not in fold}
            curves = whole["curves"]["methods"]
            whole["curves"]["methods"] = {m: c for m, c in curves.items() if m not in fold}
            if self.whole_rankings is not None:
                whole["rankings"] = {m: r.to_dict() for m, r in self.whole_rankings.items()}
        return json_ready(out)  # type: ignore[no-any-return]


def localize(
    database: Path | LoadedSession,
    queries: Path | LoadedSession,
    config: ProtocolConfig | None = None,
    *,
    model: Path | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
    rankings: int = 0,
    command: Sequence[str] | None = None,
    whole_database: WholeDatabaseConfig | None = None,
    whole_database_progress: Progress | None = None,
    fit_session: Path | LoadedSession | None = None,
    external: Sequence[ExternalSpec] = (),
) -> LocalizeRun:
    """Run the protocol on two converted sessions (paths, or sessions already loaded).

    ``whole_database`` also runs the VPR whole-database protocol
    (:func:`~relattr_viz.localization.wholedb.run_whole_database`) on the same sessions, with
    the same prototypes N, seed, methods and radius (off when None), reporting to
    ``whole_database_progress``.

    ``workers`` threads score the trials (default: one per core); results do not depend on it.
    ``rankings`` keeps each query's first database frames per method (see ``run_protocol``);
    ``command`` is the command line recorded in the results file; ``fit_session`` another
    converted session whose features fit the ``-session`` codes (:mod:`.fit_session`);
    ``external``: imported descriptors, each adding its ``ext-<name>`` methods (:func:`_open`)."""
    started, clock = datetime.now(timezone.utc).isoformat(timespec="seconds"), time.perf_counter()
    db, q, attr_model, config = _open(database, queries, model, external, config or ProtocolConfig())
    context = attr_model.context_strengths if attr_model.has_context else None
    _check_whole_rankings(q, config, rankings if whole_database is not None else 0)
    results = run_protocol(
        db.descriptors,
        q.descriptors,
        config,
        context_strengths=context,
        progress=progress,
        workers=workers,
        rankings=rankings,
        code_fits=attr_model.code_fits,
        session_fits=localize_session_codes(fit_session, db, q, config),
    )
    whole, kept = _both_whole(
        db, q, results, whole_database, context, whole_database_progress, workers, rankings
    )
    return LocalizeRun(
        database=db,
        queries=q,
        model=attr_model,
        results=results,
        whole_rankings=kept,
        started=started,
        wall_s=time.perf_counter() - clock,
        command=None if command is None else tuple(command),
        whole_database=whole,
        side_information=_side_information(db, results, attr_model),
        external=tuple(describe_external(external, db)),
    )


def _open(
    database: Path | LoadedSession,
    queries: Path | LoadedSession,
    model: Path | None,
    external: Sequence[ExternalSpec],
    config: ProtocolConfig,
) -> tuple[LoadedSession, LoadedSession, AttributeModel, ProtocolConfig]:
    """The two sessions checked as a pair (:func:`open_pair`), with the imported descriptors,
    and ``config`` with their methods (:func:`with_external`)."""
    db, q, attr_model = open_pair(database, queries, model)
    db, q = attach_external(db, q, external)
    return db, q, attr_model, with_external(config, db)


def with_external(config: ProtocolConfig, db: LoadedSession) -> ProtocolConfig:
    """``config`` with the methods of every descriptor imported into ``db`` added after its own
    (those named already kept where they are; a code needing more components than the
    descriptor has dimensions left out, as the frontier leaves out such sizes)."""
    from relattr_viz.localization.codebook import external_run_methods

    ds = db.descriptors
    added: list[str] = []
    for name, vectors in (ds.external or {}).items():
        kept, _left = external_run_methods(
            name, int(vectors.shape[1]), int(ds.scores.shape[1]), config.prototypes
        )
        added += [m for m in kept if m not in config.methods]
    return replace(config, methods=(*config.methods, *added)) if added else config


def _side_information(
    db: LoadedSession, results: LocalizationResults, model: AttributeModel
) -> dict[str, dict[str, Any]]:
    """Per method of the run: its code bytes, side information and bytes per image."""
    return side_information(
        results.config.methods,
        db.descriptors,
        results.codebook,
        {m: s["bytes_per_descriptor"] for m, s in results.summary.items()},
        context_aware=results.context_aware,
        model=model.part_bytes(),
    )


def _both_whole(
    db: LoadedSession,
    q: LoadedSession,
    results: LocalizationResults,
    whole_database: WholeDatabaseConfig | None,
    context: ContextStrengths | None,
    progress: Progress | None,
    workers: int | None,
    rankings: int,
) -> tuple[WholeDatabaseResults | None, dict[str, Rankings] | None]:
    """The whole-database protocol where asked (:func:`_whole_database`), and its rankings where
    ``rankings`` (:func:`_whole_rankings`)."""
    if whole_database is None:
        return None, None
    whole = _whole_database(
        db, q, results.config, whole_database, context, results.codebook, progress, workers
    )
    kept = _whole_rankings(db, q, results.config, rankings, context, results, whole) if rankings else None
    return whole, kept


def _whole_database(
    db: LoadedSession,
    q: LoadedSession,
    config: ProtocolConfig,
    whole_database: WholeDatabaseConfig,
    context: ContextStrengths | None,
    codes: CodeBook | None,
    progress: Progress | None,
    workers: int | None,
) -> WholeDatabaseResults:
    """The VPR whole-database protocol on the same sessions as the paper's (``config``'s
    prototypes, seed and methods, the same context strengths), reusing the codes the paper's
    protocol fit (``codes``: its results' codebook)."""
    from relattr_viz.localization.wholedb import run_whole_database

    return run_whole_database(
        db.descriptors,
        q.descriptors,
        config,
        whole_database,
        context_strengths=context,
        progress=progress,
        workers=workers,
        codes=codes,
        positives=db.positives,  # as open_pair checked them (the sets' places say the same)
    )


def _ranked_methods(results: LocalizationResults) -> list[str]:
    """The run's ranked methods, folded ``-pointwise`` twins left out (they equal their twins)."""
    fold = twins.folded(results.config.methods, results.context_aware)
    return [m for m in results.config.methods if method_spec(m).ranked and m not in fold]


def _check_whole_rankings(q: LoadedSession, config: ProtocolConfig, rankings: int) -> None:
    """ConfigError, before any work, when the whole-database rankings to keep exceed
    :data:`~relattr_viz.limits.MAX_SAVED_MATCHES` (every query with a position, every method)."""
    if not rankings:
        return
    from relattr_viz.localization.wholedb import positioned_rows

    n_q = int(positioned_rows(q.descriptors).size)
    matches = n_q * len(config.methods) * rankings
    if matches > MAX_SAVED_MATCHES:
        raise ConfigError(
            f"would keep {matches:,} whole-database matches ({n_q} queries x {len(config.methods)} "
            f"methods x {rankings}); at most {MAX_SAVED_MATCHES:,} are kept: name fewer "
            f"{option_flag('methods')}, or leave out {option_flag('save_rankings')}",
            option="save_rankings",
        )


def _whole_rankings(
    db: LoadedSession,
    q: LoadedSession,
    config: ProtocolConfig,
    k: int,
    context: ContextStrengths | None,
    results: LocalizationResults,
    whole: WholeDatabaseResults,
) -> dict[str, Rankings]:
    """Each scored query's first ``k`` whole-database matches per ranked method, on prototype
    draw 0 (the first of the run's draws), with the run's codes."""
    from relattr_viz.localization.wholedb import whole_database_matches

    dset, qset = db.descriptors, q.descriptors
    rows = whole.query_rows
    out: dict[str, Rankings] = {}
    for m in _ranked_methods(results):
        got = whole_database_matches(
            dset, qset, config, m, rows, k, 0, context, whole.positives, results.codebook
        )
        out[m] = Rankings(
            query_utime=np.asarray(qset.utime)[rows].astype(np.int64),
            top_utime=np.asarray(dset.utime)[got.top_rows].astype(np.int64),
            top_distance=got.top_distances,
            query_name=tuple(qset.name(int(r)) for r in rows),
            top_name=tuple(tuple(dset.name(int(r)) for r in row) for row in got.top_rows),
        )
    return out


def run_inputs(run: LocalizeRun) -> list[tuple[str, Path]]:
    """The files a run read (its two MCAPs, a bag's with the files in it, and its model): no
    output of it may replace one."""
    return [
        *session_inputs("database MCAP", run.database.path),
        *session_inputs("query MCAP", run.queries.path),
        ("model file", run.model.path),
    ]


def write_results(run: LocalizeRun, path: Path, force: bool = True) -> Path:
    """The machine-readable results (configuration, every trial, summary) as JSON, atomically."""
    check_distinct([("results file", Path(path))], run_inputs(run))
    data = json.dumps(run.to_dict(), indent=2, sort_keys=False, allow_nan=False).encode()
    with atomic_write(Path(path), force=force) as fh:
        fh.write(data + b"\n")
    return Path(path)
