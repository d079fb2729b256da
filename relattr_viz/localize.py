"""Stage 3: BRS/RRS place recognition between two converted sessions (``relattr-viz localize``).

Reads two MCAP files made by convert (database session, query session) through
:class:`~relattr_viz.mcapio.SessionReader`, checks that both hold descriptors made by the same
attribute model, runs the paper's protocol (:mod:`relattr_viz.localization`) and returns the results.
No image is decoded here: everything comes from the descriptor channel.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
import numpy.typing as npt

from relattr_viz.atomic import atomic_write, check_distinct
from relattr_viz.errors import McapFormatError, ModelError, printable
from relattr_viz.geo import NCLT_GEO, GeoReference
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import DescriptorSet, LocalizationResults, ProtocolConfig, run_protocol, twins
from relattr_viz.mcapio import SessionReader
from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.mcapio.reader import open_mcap, session_file
from relattr_viz.progress import Progress

if TYPE_CHECKING:
    from relattr_viz.attributes.model import AttributeModel
    from relattr_viz.localization.config import WholeDatabaseConfig
    from relattr_viz.localization.wholedb import WholeDatabaseResults

__all__ = [
    "RESULTS_SCHEMA_VERSION",
    "LoadedSession",
    "LocalizeRun",
    "describe_inputs",
    "file_sha256",
    "json_ready",
    "load_session",
    "localize",
    "open_pair",
    "resolve_model",
    "run_inputs",
    "run_versions",
    "write_results",
]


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
    sha256: str = ""  # of the MCAP file as read
    #: (device, inode, size, mtime) of the file as read: a later read by path must find the same file
    identity: tuple[int, int, int, int] | None = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (sent to or from a Ray worker) without the open file, which stays here."""
        state = dict(self.__dict__)
        state.pop("_held", None)
        return state

    def _reader(self) -> SessionReader:
        """The session's MCAP as it was read: the file held open since :func:`load_session` (a
        file replaced at the path since is not read), else the path, which must still be that file."""
        held: BinaryIO | None = self.__dict__.get("_held")
        if held is not None and not held.closed:
            return SessionReader(self.path, stream=held)
        reader = SessionReader(self.path)
        if self.identity is not None and _identity(reader._fh) != self.identity:
            reader.close()
            raise McapFormatError(
                "was replaced or changed since this run read it; run again on the file as it is now",
                self.path,
            )
        return reader

    def describe(self) -> dict[str, Any]:
        """What the results file says of this input: where it is, its hash, its session and model."""
        return {
            "path": printable(str(self.path.resolve())),
            "sha256": self.sha256,
            "session": self.session,
            "frames": int(self.descriptors.utime.shape[0]),
            "model": {"name": self.channel.model_name, "sha256": self.channel.model_sha256},
        }

    def name(self, row: int) -> str:
        """Where frame ``row``'s image came from: a VPR image's file name, an NCLT frame's
        ``Cam<k>/<utime>.tiff``; its utime as text for a file written before names were kept."""
        return self.descriptors.name(row)

    def jpeg(self, rows: Sequence[int]) -> dict[int, bytes]:
        """JPEG bytes of the given rows, read from the MCAP on demand."""
        ut = self.descriptors.utime
        wanted = {int(ut[r]): int(r) for r in rows}
        with self._reader() as reader:
            return {wanted[u]: data for u, data in reader.images(list(wanted))}

    def latlon(self) -> npt.NDArray[np.float64]:
        """``(n, 2)`` latitude and longitude of every row from the GPS channel (NaN: no fix)."""
        with self._reader() as reader:
            fixes = reader.gps()
        ut = self.descriptors.utime
        out = np.full((ut.shape[0], 2), np.nan, dtype=np.float64)
        if fixes.utime.size:
            at = np.clip(np.searchsorted(fixes.utime, ut), 0, fixes.utime.size - 1)
            hit = fixes.utime[at] == ut
            out[hit, 0] = fixes.latitude[at[hit]]
            out[hit, 1] = fixes.longitude[at[hit]]
        return out


def file_sha256(path: Path) -> str:
    """The sha256 of a file's bytes, read in chunks."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _identity(fh: BinaryIO) -> tuple[int, int, int, int]:
    st = os.fstat(fh.fileno())
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def _digest(fh: BinaryIO) -> str:
    digest = hashlib.sha256()
    fh.seek(0)
    for chunk in iter(lambda: fh.read(1 << 20), b""):
        digest.update(chunk)
    return digest.hexdigest()


def load_session(path: Path) -> LoadedSession:
    """Frames, poses, classes and descriptors of one converted session (and the file's sha256).

    The file is opened once and held: its sha256, its arrays and, later, the images of a recording
    all come from that one file, even if another file is put at ``path`` meanwhile.
    """
    held = open_mcap(session_file(Path(path)))
    try:
        loaded = _load(Path(path), held)
    except BaseException:
        held.close()
        raise
    object.__setattr__(loaded, "_held", held)
    return loaded


def _load(path: Path, held: BinaryIO) -> LoadedSession:
    with SessionReader(path, stream=held) as reader:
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
        names=frames.names,
    )
    return LoadedSession(
        path=Path(path),
        session=info.session,
        grid=info.grid,
        channel=desc.info,
        descriptors=ds,
        z_down=frames.xyz[:, 2].copy(),
        geo=info.geo,
        sha256=_digest(held),
        identity=_identity(held),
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


def _same_descriptors(model_file: Path) -> tuple[str, ...]:
    """The sha256 of earlier files of a shipped model that its card lists as making the same
    descriptors (the same feature and ranker tensors; e.g. before code fits were added)."""
    card = model_file.with_name(model_file.name.replace(".safetensors", ".card.json"))
    try:
        listed = json.loads(card.read_text()).get("same_descriptors_as_sha256", [])
    except (OSError, ValueError):
        return ()
    return tuple(str(s) for s in listed) if isinstance(listed, list) else ()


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
    for path in shipped_models().values():
        # an earlier file of a shipped model whose descriptors this one makes alike (its card says)
        if channel.model_sha256 in _same_descriptors(path):
            return load_model(path)
    raise ModelError(
        f"the descriptors were made by {_short(channel)}, which is not a shipped model; "
        "pass it with --model FILE"
    )


#: the layout of the results file (schemas/localize-results.schema.json); raised on any change
RESULTS_SCHEMA_VERSION = 4
#: the distributions whose versions a results file records
VERSIONED = ("relattr-viz", "numpy", "numba", "torch", "rerun-sdk", "mcap")

#: what a reader of the results file needs to know to read the numbers
RESULTS_NOTES = {
    "ties": (
        "Every AP, recall, error quantile and PR figure is its exact expected value when database "
        "frames at equal descriptor distance are put in uniformly random order (never sampled); "
        "hence fractional recalls such as 0.65 for a single query."
    ),
    "class_protocol": (
        "map/recall_at_K: a match is correct when it lies in the query's place class (grid cell); "
        "map_std is the sample std over trials."
    ),
    "metric_space": (
        "metric_recall_at_K: a database frame within positive_radius_m metres is a positive; queries "
        "with none in the trial's database are left out (n_metric_queries were kept). error_*_m: "
        "metres from the query to its top match (tied top matches weighted equally, inverse-CDF "
        "quantiles). auc_pr, recall_at_100_precision: the top-1 precision-recall curve over the "
        "queries, ranked by their top match's descriptor distance (VPR-Bench), trapezoid from "
        "(recall 0, precision 1). NaN is written as null."
    ),
    "whole_database": (
        "whole_database: the VPR protocol on the same sessions. Every query ranks every database "
        "frame with a position (in the grid or not); positives lie within positive_radius_m metres; "
        "queries without one are left out (queries_left_out). Prototype-dependent methods are scored "
        "on each of `draws` seeded draws of N database frames (summary: mean and sample std over "
        "draws); the others once (std 0). null when the run was made without it."
    ),
    "distances": "descriptor distances (top_distance) are in descriptor units, not metres",
    "rankings": (
        "top_utime lists each query's first database frames, ties broken by database row; "
        "query_name and top_name name the same frames by their source (a VPR image's file name, "
        "an NCLT frame's Cam<k>/<utime>.tiff)"
    ),
    "folded": (
        "without a context-aware ranker each -pointwise method equals its twin (brs, rrs, "
        "rrs-strength): folded maps it to the twin whose summary row it shares; its per-trial "
        "figures stay under trials"
    ),
}


def describe_inputs(database: LoadedSession, queries: LoadedSession, model: AttributeModel) -> dict[str, Any]:
    """What a run read: both sessions (paths, sha256, frames), the model file and the grid."""
    return {
        "database": database.describe(),
        "queries": queries.describe(),
        "model": {
            "name": model.name,
            "path": printable(str(model.path.resolve())),
            "sha256": model.sha256,
            "feature_name": model.feature_name,
        },
        "grid": database.grid.to_dict(),
    }


def run_versions() -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def json_ready(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value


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

    @property
    def same_session(self) -> bool:
        """Whether database and queries are the same file or the same session."""
        db, q = self.database, self.queries
        return db.path.resolve() == q.path.resolve() or (bool(db.session) and db.session == q.session)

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
        out.update(self.results.to_dict())
        res = self.results
        fold = twins.folded(res.config.methods, res.context_aware)
        out["folded"] = fold  # one summary row per distinct method
        out["summary"] = {m: s for m, s in out["summary"].items() if m not in fold}
        out["whole_database"] = None if self.whole_database is None else self.whole_database.to_dict()
        if out["whole_database"] is not None:  # the same folding in the whole-database summary
            whole = out["whole_database"]
            whole["summary"] = {m: s for m, s in whole["summary"].items() if m not in fold}
        return json_ready(out)  # type: ignore[no-any-return]


def open_pair(
    database: Path | LoadedSession, queries: Path | LoadedSession, model: Path | None = None
) -> tuple[LoadedSession, LoadedSession, AttributeModel]:
    """The two sessions (paths, or sessions already loaded) and the model that made their
    descriptors, once checked to be comparable: one model, one grid, one local frame."""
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
    return db, q, attr_model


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
) -> LocalizeRun:
    """Run the protocol on two converted sessions (paths, or sessions already loaded).

    ``whole_database`` also runs the VPR whole-database protocol
    (:func:`~relattr_viz.localization.wholedb.run_whole_database`) on the same sessions, with
    the same prototypes N, seed, methods and radius (off when None), reporting to
    ``whole_database_progress``.

    ``workers`` threads score the trials (default: one per core); results do not depend on it.
    ``rankings`` keeps each query's first database frames per method (see ``run_protocol``);
    ``command`` is the command line recorded in the results file.
    """
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    clock = time.perf_counter()
    config = config or ProtocolConfig()
    db, q, attr_model = open_pair(database, queries, model)
    context = attr_model.context_strengths if attr_model.has_context else None
    results = run_protocol(
        db.descriptors,
        q.descriptors,
        config,
        context_strengths=context,
        progress=progress,
        workers=workers,
        rankings=rankings,
        code_fits=attr_model.code_fits,
    )
    whole = None
    if whole_database is not None:
        from relattr_viz.localization.wholedb import run_whole_database

        whole = run_whole_database(
            db.descriptors,
            q.descriptors,
            config,
            whole_database,
            context_strengths=context,
            progress=whole_database_progress,
            workers=workers,
            codes=results.codebook,
        )
    return LocalizeRun(
        database=db,
        queries=q,
        model=attr_model,
        results=results,
        started=started,
        wall_s=time.perf_counter() - clock,
        command=None if command is None else tuple(command),
        whole_database=whole,
    )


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
    data = json.dumps(run.to_dict(), indent=2, sort_keys=False, allow_nan=False).encode()
    with atomic_write(Path(path), force=force) as fh:
        fh.write(data + b"\n")
    return Path(path)
