"""Converted sessions as localize reads them: an MCAP's descriptors, poses, place classes and
positives (:class:`LoadedSession`), held open and read once, and the attribute model that made them."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import McapFormatError, ModelError, option_flag, printable
from relattr_viz.geo import NCLT_GEO, GeoReference
from relattr_viz.grid import NO_CLASS, PlaceGrid
from relattr_viz.infiles import read_json
from relattr_viz.limits import MAX_CARD_BYTES
from relattr_viz.localization import DescriptorSet
from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.mcapio.mcap_file import open_mcap
from relattr_viz.mcapio.reader import SessionReader, session_file
from relattr_viz.positive_kinds import RADIUS
from relattr_viz.runs.positives import pair_positives, session_positives

if TYPE_CHECKING:
    from relattr_viz.attributes.model import AttributeModel

__all__ = ["LoadedSession", "file_sha256", "load_session", "open_pair", "resolve_model"]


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
    #: how its whole-database positives are defined (:mod:`relattr_viz.positive_kinds`; "": cannot be)
    positives: str = RADIUS
    metadata: dict[str, Any] = field(default_factory=dict)  # the file's metadata record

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
                f"with descriptors on (the default): relattr-viz convert ROOT {option_flag('session')} DATE "
                f"{option_flag('out')} FILE",
                path,
            )
        frames = reader.frames()
        desc = reader.descriptors()
        kind, places = session_positives(info.metadata, frames, reader.place_ids(), Path(path))
    if not np.array_equal(frames.utime, desc.utime):
        raise McapFormatError("descriptor and pose channels do not hold the same frames", path)
    _check_unique_times(frames.utime, Path(path))
    _check_classes(frames.class_id, frames.utime, info.grid, Path(path))
    ds = DescriptorSet(
        utime=frames.utime,
        x=frames.xyz[:, 0].copy(),
        y=frames.xyz[:, 1].copy(),
        classes=frames.class_id,
        scores=desc.scores,
        absolute=desc.absolute if desc.absolute.shape[1] else None,
        features=desc.features,
        names=frames.names,
        places=places,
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
        positives=kind,
        metadata=dict(info.metadata),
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


def _check_classes(
    classes: npt.NDArray[np.integer[Any]], utime: npt.NDArray[np.int64], grid: PlaceGrid, path: Path
) -> None:
    """Every frame's place class is a cell of the session's own grid, or off it (``NO_CLASS``): a
    class beyond the grid would only show later as a pair with too few shared cells."""
    n = grid.num_classes
    bad = np.flatnonzero((classes != NO_CLASS) & ((classes < 0) | (classes >= n)))
    if bad.size:
        first = int(bad[0])
        raise McapFormatError(
            f"frame {first} (utime {int(utime[first])}) has place class {int(classes[first])}, which is "
            f"not a cell of the session's {grid.cols} x {grid.rows} grid (0..{n - 1}, or {NO_CLASS} off "
            f"it); {bad.size} frame(s) have such a class",
            path,
        )


def _short(info: DescriptorChannelInfo) -> str:
    return f"{info.model_name} (sha256 {info.model_sha256[:12]})"


def _same_descriptors(model_file: Path) -> tuple[str, ...]:
    """The sha256 of earlier files of a shipped model that its card lists as making the same
    descriptors (the same feature and ranker tensors; e.g. before code fits were added)."""
    card = model_file.with_name(model_file.name.replace(".safetensors", ".card.json"))
    try:  # a regular file of JSON within a size limit (never a FIFO that blocks the run)
        document = read_json(card, ModelError, "model card", MAX_CARD_BYTES)
    except ModelError:
        return ()
    listed = document.get("same_descriptors_as_sha256", []) if isinstance(document, dict) else []
    return tuple(str(s) for s in listed) if isinstance(listed, list) else ()


def resolve_model(channel: DescriptorChannelInfo, model: Path | None) -> AttributeModel:
    """The attribute model that made ``channel``: the given file, or the shipped one with its hash."""
    from relattr_viz.attributes.model import load_model, shipped_models

    if model is not None:
        loaded = load_model(model)
        if loaded.sha256 != channel.model_sha256:
            raise ModelError(
                f"is not the model that made the descriptors: they were made by {_short(channel)}, "
                f"this file is sha256 {loaded.sha256[:12]}; convert again with {option_flag('model')} "
                f"{model}, or pass the model that made them",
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
        f"pass it with {option_flag('model')} FILE"
    )


def open_pair(
    database: Path | LoadedSession, queries: Path | LoadedSession, model: Path | None = None
) -> tuple[LoadedSession, LoadedSession, AttributeModel]:
    """The two sessions (paths, or sessions already loaded) and the model that made their
    descriptors, once checked to be comparable: one model, one grid, one local frame, positives
    defined alike (:func:`~relattr_viz.runs.positives.pair_positives`)."""
    db = database if isinstance(database, LoadedSession) else load_session(database)
    q = queries if isinstance(queries, LoadedSession) else load_session(queries)
    if db.channel.model_sha256 != q.channel.model_sha256:
        raise ModelError(
            f"descriptor channels come from different models: {db.path} has {_short(db.channel)}, "
            f"{q.path} has {_short(q.channel)}; convert both with the same {option_flag('model')}"
        )
    pair_positives(
        (db.path, db.positives, db.metadata, db.descriptors.places),
        (q.path, q.positives, q.metadata, q.descriptors.places),
    )
    if db.grid != q.grid:
        raise McapFormatError(
            f"the two sessions use different place-class grids ({db.grid.to_dict()} vs {q.grid.to_dict()}); "
            f"convert the queries with {option_flag('grid_from')} {db.path}",
            q.path,
        )
    if db.geo != q.geo:
        raise McapFormatError(
            f"the two sessions use different local frames ({db.geo.describe()} vs {q.geo.describe()}), "
            f"so their positions are not comparable; convert the queries with {option_flag('grid_from')} "
            f"{db.path}",
            q.path,
        )
    _check_same_scale(db, q)
    attr_model = resolve_model(db.channel, model)
    return db, q, attr_model


def _image_scale(session: LoadedSession) -> float | None:
    """The image scale the session was converted at, as its metadata records it (None: not recorded)."""
    options = session.metadata.get("options")
    scale = options.get("scale") if isinstance(options, dict) else None
    return float(scale) if isinstance(scale, int | float) and not isinstance(scale, bool) else None


def _check_same_scale(db: LoadedSession, q: LoadedSession) -> None:
    """Descriptors of images resized to different scales are not comparable (features of a
    half-size image are not those of the full one): both sessions must be converted at one scale."""
    ds, qs = _image_scale(db), _image_scale(q)
    if ds is not None and qs is not None and ds != qs:
        raise McapFormatError(
            f"was converted at image scale {qs:g} and the database ({db.path}) at {ds:g}; descriptors "
            f"of images at two scales are not comparable: convert both with one {option_flag('scale')}",
            q.path,
        )
