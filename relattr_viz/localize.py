"""Stage 3: BRS/RRS place recognition between two converted sessions (``relattr-viz localize``).

Reads two MCAP files made by convert (database session, query session) through
:class:`~relattr_viz.mcapio.SessionReader`, checks that both hold descriptors made by the same
attribute model, runs the paper's protocol (:mod:`relattr_viz.localization`) and returns the results.
No image is decoded here: everything comes from the descriptor channel.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from relattr_viz.atomic import atomic_write, check_distinct
from relattr_viz.errors import McapFormatError, ModelError
from relattr_viz.geo import NCLT_GEO, GeoReference
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import DescriptorSet, LocalizationResults, ProtocolConfig, run_protocol
from relattr_viz.mcapio import SessionReader
from relattr_viz.mcapio.channels import DescriptorChannelInfo

if TYPE_CHECKING:
    from relattr_viz.attributes.model import AttributeModel

__all__ = [
    "LoadedSession",
    "LocalizeRun",
    "load_session",
    "localize",
    "resolve_model",
    "run_inputs",
    "write_results",
]

Progress = Callable[[int, int | None], None]


@dataclass(frozen=True)
class LoadedSession:
    """One converted session as arrays; row i of ``descriptors`` is frame i."""

    path: Path
    session: str
    grid: PlaceGrid
    channel: DescriptorChannelInfo
    descriptors: DescriptorSet
    z_down: npt.NDArray[np.float64]
    geo: GeoReference = NCLT_GEO

    def jpeg(self, rows: Sequence[int]) -> dict[int, bytes]:
        """JPEG bytes of the given rows, read from the MCAP on demand."""
        ut = self.descriptors.utime
        wanted = {int(ut[r]): int(r) for r in rows}
        with SessionReader(self.path) as reader:
            return {wanted[u]: data for u, data in reader.images(list(wanted))}

    def latlon(self) -> npt.NDArray[np.float64]:
        """``(n, 2)`` latitude and longitude of every row from the GPS channel (NaN: no fix)."""
        with SessionReader(self.path) as reader:
            fixes = reader.gps()
        ut = self.descriptors.utime
        out = np.full((ut.shape[0], 2), np.nan, dtype=np.float64)
        if fixes.utime.size:
            at = np.clip(np.searchsorted(fixes.utime, ut), 0, fixes.utime.size - 1)
            hit = fixes.utime[at] == ut
            out[hit, 0] = fixes.latitude[at[hit]]
            out[hit, 1] = fixes.longitude[at[hit]]
        return out


def load_session(path: Path) -> LoadedSession:
    """Frames, poses, classes and descriptors of one converted session."""
    with SessionReader(Path(path)) as reader:
        info = reader.info
        if reader.descriptor_info() is None:
            raise McapFormatError(
                "has no /descriptors channel; localize needs it. Convert the session again "
                "with descriptors on (the default): relattr-viz convert ROOT --session DATE --out FILE",
                path,
            )
        frames = reader.frames()
        desc = reader.descriptors()
    if not np.array_equal(frames.utime, desc.utime):
        raise McapFormatError("descriptor and pose channels do not hold the same frames", path)
    _check_unique_times(frames.utime, Path(path))
    ds = DescriptorSet(
        utime=frames.utime,
        x=frames.xyz[:, 0].copy(),
        y=frames.xyz[:, 1].copy(),
        classes=frames.class_id,
        scores=desc.scores,
        absolute=desc.absolute if desc.absolute.shape[1] else None,
        features=desc.features,
    )
    return LoadedSession(
        path=Path(path),
        session=info.session,
        grid=info.grid,
        channel=desc.info,
        descriptors=ds,
        z_down=frames.xyz[:, 2].copy(),
        geo=info.geo,
    )


def _check_unique_times(utime: npt.NDArray[np.int64], path: Path) -> None:
    """Each frame is found by its time (its image, in a recording): two frames may not share one."""
    ordered = np.sort(utime)
    same = np.flatnonzero(np.diff(ordered) == 0)
    if same.size:
        raise McapFormatError(
            f"{same.size} frame(s) share their time with another frame (first: utime "
            f"{int(ordered[same[0]])}); convert the session again, which keeps one frame per time",
            path,
        )


def _short(info: DescriptorChannelInfo) -> str:
    return f"{info.model_name} (sha256 {info.model_sha256[:12]})"


def resolve_model(channel: DescriptorChannelInfo, model: Path | None) -> AttributeModel:
    """The attribute model that made ``channel``: the given file, or the shipped one with its hash."""
    from relattr_viz.attributes.model import load_model, shipped_models

    if model is not None:
        loaded = load_model(model)
        if loaded.sha256 != channel.model_sha256:
            raise ModelError(
                f"is not the model that made the descriptors: they were made by {_short(channel)}, "
                f"this file is sha256 {loaded.sha256[:12]}; convert again with --model {model}, "
                "or pass the model that made them",
                model,
            )
        return loaded
    for path in shipped_models().values():
        # the model's identity is the hash of its file: only the matching file is loaded
        if hashlib.sha256(path.read_bytes()).hexdigest() == channel.model_sha256:
            return load_model(path)
    raise ModelError(
        f"the descriptors were made by {_short(channel)}, which is not a shipped model; "
        "pass it with --model FILE"
    )


@dataclass(frozen=True)
class LocalizeRun:
    database: LoadedSession
    queries: LoadedSession
    model: AttributeModel
    results: LocalizationResults

    def to_dict(self) -> dict[str, Any]:
        from relattr_viz import __version__

        out = self.results.to_dict()
        out["inputs"] = {
            "database": {"path": str(self.database.path), "session": self.database.session},
            "queries": {"path": str(self.queries.path), "session": self.queries.session},
            "model": {
                "name": self.model.name,
                "sha256": self.model.sha256,
                "feature_name": self.model.feature_name,
                "context_ranker": self.model.has_context,
            },
            "grid": self.database.grid.to_dict(),
            "tool_version": __version__,
        }
        return out


def localize(
    database: Path | LoadedSession,
    queries: Path | LoadedSession,
    config: ProtocolConfig | None = None,
    *,
    model: Path | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
) -> LocalizeRun:
    """Run the protocol on two converted sessions (paths, or sessions already loaded).

    ``workers`` threads score the trials (default: one per core); results do not depend on it.
    """
    config = config or ProtocolConfig()
    db = database if isinstance(database, LoadedSession) else load_session(database)
    q = queries if isinstance(queries, LoadedSession) else load_session(queries)
    if db.channel.model_sha256 != q.channel.model_sha256:
        raise ModelError(
            f"descriptor channels come from different models: {db.path} has {_short(db.channel)}, "
            f"{q.path} has {_short(q.channel)}; convert both with the same --model"
        )
    if db.grid != q.grid:
        raise McapFormatError(
            f"the two sessions use different place-class grids ({db.grid.to_dict()} vs {q.grid.to_dict()}); "
            f"convert the queries with --grid-from {db.path}",
            q.path,
        )
    if db.geo != q.geo:
        raise McapFormatError(
            f"the two sessions use different local frames ({db.geo.describe()} vs {q.geo.describe()}), "
            f"so their positions are not comparable; convert the queries with --grid-from {db.path}",
            q.path,
        )
    attr_model = resolve_model(db.channel, model)
    context = attr_model.context_strengths if attr_model.has_context else None
    results = run_protocol(
        db.descriptors, q.descriptors, config, context_strengths=context, progress=progress, workers=workers
    )
    return LocalizeRun(database=db, queries=q, model=attr_model, results=results)


def run_inputs(run: LocalizeRun) -> list[tuple[str, Path]]:
    """The files a run read (its two MCAPs and its model): no output of it may replace one."""
    return [
        ("database MCAP", run.database.path),
        ("query MCAP", run.queries.path),
        ("model file", run.model.path),
    ]


def write_results(run: LocalizeRun, path: Path, force: bool = True) -> Path:
    """The machine-readable results (configuration, every trial, summary) as JSON, atomically."""
    check_distinct([("results file", Path(path))], run_inputs(run))
    data = json.dumps(run.to_dict(), indent=2, sort_keys=False).encode()
    with atomic_write(Path(path), force=force) as fh:
        fh.write(data + b"\n")
    return Path(path)
