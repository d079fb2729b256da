"""A frontier run: two converted sessions -> the sweep -> its JSON, and the files of its folder.

:func:`frontier` loads and checks the two sessions as :func:`~relattr_viz.runs.localize.localize`
does (:func:`~relattr_viz.runs.sessions.open_pair`), runs
:func:`~relattr_viz.localization.frontier.sweep_frontier`, and returns a :class:`FrontierRun`
whose :meth:`~FrontierRun.to_dict` is the self-describing ``frontier.json``
(``schemas/frontier.schema.json``), written atomically by :func:`write_frontier_results`. The
files of one output folder are named, and checked before any work, by the frontier stage
(:mod:`relattr_viz.stages.frontier`), which writes the figure and the recording, views of the run
(:mod:`relattr_viz.viz.frontier_plot`, :mod:`relattr_viz.viz.frontier_view`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

from relattr_viz.atomic import atomic_write
from relattr_viz.attributes.model import AttributeModel
from relattr_viz.localization.frontier import session_code_sizes, sweep_frontier
from relattr_viz.localization.frontier_types import FrontierConfig, FrontierResults
from relattr_viz.progress import Progress
from relattr_viz.runs.descriptor_files import ExternalSpec
from relattr_viz.runs.external import attach_external, describe_external
from relattr_viz.runs.fit_session import fit_session_codes
from relattr_viz.runs.results import describe_inputs, json_ready, run_versions
from relattr_viz.runs.sessions import LoadedSession, open_pair

if TYPE_CHECKING:
    from relattr_viz.codes import CodeFits

__all__ = [
    "FRONTIER_SCHEMA_VERSION",
    "FrontierRun",
    "frontier",
    "write_frontier_results",
]

FRONTIER_SCHEMA_VERSION = 2


@dataclass(frozen=True)
class FrontierRun:
    """The sweep of two sessions with what it was made from: their files, the model, the command."""

    database: LoadedSession
    queries: LoadedSession
    model: AttributeModel
    results: FrontierResults
    started: str = ""
    wall_s: float = 0.0
    command: tuple[str, ...] | None = None
    #: the imported descriptors (``--ext``) as the JSON's inputs list them
    external: tuple[dict[str, Any], ...] = ()

    @property
    def title(self) -> str:
        """``<database session> vs <query session>``: the figure's and the recording's title."""
        db, q = self.database, self.queries
        return f"{db.session or db.path.stem} vs {q.session or q.path.stem}"

    def to_dict(self) -> dict[str, Any]:
        """The self-describing ``frontier.json`` (``schemas/frontier.schema.json``)."""
        out: dict[str, Any] = {
            "schema_version": FRONTIER_SCHEMA_VERSION,
            "created": self.started,
            "command": list(self.command) if self.command is not None else None,
            "wall_s": round(self.wall_s, 3),
            "versions": run_versions(),
            "inputs": describe_inputs(self.database, self.queries, self.model),
            "notes": {
                "bytes": "bytes per image of each method's descriptor, from the code itself",
                "side_bytes": (
                    "what a method holds besides each image's code, as in localize's side_information "
                    "(a code's fit; BRS/RRS's prototypes and model heads; the shared backbone not counted); "
                    "bytes_per_image = bytes + side_bytes / database frames; fit_on_evaluated_database: "
                    "a -map code, fit on the evaluated database (transductive: an upper reference)"
                ),
                "positives": "the whole-database protocol's positives: radius, place or list",
                "class_map": "the paper's class protocol: mAP mean and std over trials",
                "whole_recall_at_1": (
                    "the whole-database protocol: Recall@1 with the sessions' own positives (within "
                    "positive_radius_m where positions are real, the same place or the ground-truth "
                    "lists where they are made up: inputs says which), mean and std over prototype "
                    "draws (0 for methods without prototypes); null when it was not run"
                ),
                "prototypes": "the N a point was scored at (codes and nn-feature do not use prototypes)",
            },
        }
        if self.external:
            out["inputs"]["external"] = list(self.external)
        out.update(self.results.to_dict())
        return json_ready(out)  # type: ignore[no-any-return]


def frontier(
    database: Path | LoadedSession,
    queries: Path | LoadedSession,
    config: FrontierConfig | None = None,
    *,
    model: Path | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
    command: Sequence[str] | None = None,
    fit_progress: Progress | None = None,
    fit_session: Path | LoadedSession | None = None,
    external: Sequence[ExternalSpec] = (),
) -> FrontierRun:
    """Sweep the frontier of two converted sessions (module doc); ``progress`` counts the
    sweep's scoring, ``fit_progress`` the codes fit before it; ``fit_session`` adds the codes
    fit on another converted session (:mod:`.fit_session`)."""
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    clock = time.perf_counter()
    if fit_progress is not None:
        fit_progress(0, None)  # shown from the start: loading, then the codes fit before the sweep
    db, q, attr_model = open_pair(database, queries, model)
    db, q = attach_external(db, q, external)
    results = sweep_frontier(
        db.descriptors,
        q.descriptors,
        config,
        context_strengths=attr_model.context_strengths if attr_model.has_context else None,
        code_fits=attr_model.code_fits,
        progress=progress,
        workers=workers,
        fit_progress=fit_progress,
        session_fits=_session_fits(fit_session, db, q, config or FrontierConfig()),
        model_parts=attr_model.part_bytes(),
    )
    return FrontierRun(
        database=db,
        queries=q,
        model=attr_model,
        results=results,
        started=started,
        wall_s=time.perf_counter() - clock,
        command=None if command is None else tuple(command),
        external=tuple(describe_external(external, db)),
    )


def _session_fits(
    path: Path | LoadedSession | None, db: LoadedSession, q: LoadedSession, config: FrontierConfig
) -> CodeFits | None:
    from relattr_viz.codes import Scheme

    if path is None or db.descriptors.features is None:
        return None
    sizes = session_code_sizes(config, int(db.descriptors.features.shape[1]))
    wanted = [(Scheme(s), b) for s, b in sizes]
    return fit_session_codes(path, db, q, wanted, config.protocol.seed)


def write_frontier_results(run: FrontierRun, path: Path, force: bool = False) -> Path:
    """``frontier.json`` (:meth:`FrontierRun.to_dict`), written atomically; returns ``path``."""
    data = json.dumps(run.to_dict(), indent=2, allow_nan=False).encode()
    with atomic_write(path, force=force) as fh:
        fh.write(data + b"\n")
    return path
