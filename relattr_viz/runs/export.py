"""A converted session's descriptors in the field's formats (``relattr-viz export``).

By the output's suffix:

- ``FILE.h5`` / ``FILE.hdf5``: hloc's global-features layout, one group per frame named by its
  source file name (a name with ``/`` is a nested group, as h5py and hloc make it), holding
  ``global_descriptor`` (the chosen descriptor: the backbone features, float16 as stored, or the
  attribute scores, float32) and beside it, ignored by hloc, ``features``, ``attribute_scores``,
  ``position`` (x, y, z in the session's local metres, NCLT's x north, y east, z down),
  ``place_class`` (the grid cell, -1 outside) and ``place_ids`` (the frame's place ids, empty
  where the session has none), ``utime``. The file's attributes name the session, its MCAP's
  sha256, the model and the attribute names.
- ``FILE.npz``: the same as arrays: ``descriptors`` (the chosen one), ``names``, ``features``,
  ``attribute_scores``, ``position``, ``place_class``, ``utime``, and the place ids as
  ``place_ids`` with ``place_ids_offsets`` (row ``i``'s ids are
  ``place_ids[offsets[i]:offsets[i + 1]]``).
- ``FILE.npy``: the chosen matrix, with ``FILE.names.txt`` (one name a line) and
  ``FILE.frames.csv`` (name, utime, x, y, z, place_class, place_ids separated by ``;``) beside it.

Each file is written to a temporary sibling and renamed (:mod:`relattr_viz.atomic`).
:mod:`.descriptor_files` reads all three back (``--ext``).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.atomic import atomic_path, atomic_write, check_output_path
from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.runs.descriptor_files import HDF5_SUFFIXES, HLOC_KEY, names_file
from relattr_viz.runs.sessions import LoadedSession

__all__ = ["EXPORT_DESCRIPTORS", "export_outputs", "export_session"]

#: what ``global_descriptor`` (``descriptors``) holds: the session's arrays by name
EXPORT_DESCRIPTORS = ("features", "scores")


def export_outputs(out: Path) -> list[Path]:
    """The files an export to ``out`` writes (its suffix picks the format, module doc)."""
    suffix = out.suffix.lower()
    if suffix in (*HDF5_SUFFIXES, ".npz"):
        return [out]
    if suffix == ".npy":
        return [out, names_file(out), out.with_name(out.name[: -len(".npy")] + ".frames.csv")]
    raise ConfigError(
        f"must end in .h5 or .hdf5 (hloc's global features), .npz or .npy, got {out.name}", option="out"
    )


def _arrays(session: LoadedSession, what: str) -> dict[str, npt.NDArray[Any]]:
    ds = session.descriptors
    if what not in EXPORT_DESCRIPTORS:
        raise ConfigError(
            f"must be one of {', '.join(EXPORT_DESCRIPTORS)}, got {what!r}", option="descriptor"
        )
    if ds.features is None:
        raise DatasetError("has no feature vectors to export", session.path)
    features = np.asarray(ds.features)
    scores = np.asarray(ds.scores, dtype=np.float32)
    return {
        "descriptors": features if what == "features" else scores,
        "features": features,
        "attribute_scores": scores,
        "position": np.stack([np.asarray(ds.x), np.asarray(ds.y), session.z_down], axis=1),
        "place_class": np.asarray(ds.classes, dtype=np.int32),
        "utime": np.asarray(ds.utime, dtype=np.int64),
    }


def _place_ids(session: LoadedSession) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    places = session.descriptors.places
    n = len(session.descriptors)
    if places is None:
        return np.zeros(n + 1, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.asarray(places.offsets, dtype=np.int64), np.asarray(places.ids, dtype=np.int64)


def _names(session: LoadedSession) -> list[str]:
    names = [session.name(r) for r in range(len(session.descriptors))]
    bad = [n for n in names if not n or any(c in n for c in "\n\r\x00") or n.startswith("/")]
    if bad:
        raise DatasetError(f"holds frame names no descriptor file can hold (first: {bad[0]!r})", session.path)
    return names


def _write_hdf5(session: LoadedSession, out: Path, what: str, force: bool) -> None:
    try:
        import h5py
    except ImportError:
        raise ConfigError("an .h5 export needs h5py: pip install 'relattr-viz[hloc]'", option="out") from None
    arrays = _arrays(session, what)
    offsets, ids = _place_ids(session)
    with atomic_path(out, force=force) as tmp, h5py.File(tmp, "w") as fd:
        fd.attrs["session"] = session.session
        fd.attrs["mcap_sha256"] = session.sha256
        fd.attrs["model"] = session.channel.model_name
        fd.attrs["model_sha256"] = session.channel.model_sha256
        fd.attrs["global_descriptor"] = what
        for row, name in enumerate(_names(session)):
            group = fd.create_group(name)
            group.create_dataset(HLOC_KEY, data=arrays["descriptors"][row])
            for key in ("features", "attribute_scores", "position", "place_class", "utime"):
                group.create_dataset(key, data=arrays[key][row])
            group.create_dataset("place_ids", data=ids[offsets[row] : offsets[row + 1]])


def _write_npz(session: LoadedSession, out: Path, what: str, force: bool) -> None:
    arrays = _arrays(session, what)
    offsets, ids = _place_ids(session)
    buffer = io.BytesIO()
    names = np.array(_names(session), dtype=str)
    arrays.update(names=names, place_ids=ids, place_ids_offsets=offsets)
    np.savez(buffer, allow_pickle=False, **arrays)
    with atomic_write(out, force=force) as fh:
        fh.write(buffer.getvalue())


def _write_npy(session: LoadedSession, outputs: list[Path], what: str, force: bool) -> None:
    arrays = _arrays(session, what)
    names = _names(session)
    offsets, ids = _place_ids(session)
    buffer = io.BytesIO()
    np.save(buffer, arrays["descriptors"], allow_pickle=False)
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(["name", "utime", "x", "y", "z", "place_class", "place_ids"])
    for row, name in enumerate(names):
        x, y, z = (repr(float(v)) for v in arrays["position"][row])
        own = ";".join(str(int(i)) for i in ids[offsets[row] : offsets[row + 1]])
        writer.writerow([name, int(arrays["utime"][row]), x, y, z, int(arrays["place_class"][row]), own])
    contents = [buffer.getvalue(), "".join(n + "\n" for n in names).encode(), table.getvalue().encode()]
    for path, data in zip(outputs, contents, strict=True):
        with atomic_write(path, force=force) as fh:
            fh.write(data)


def export_session(
    session: LoadedSession, out: Path, what: str = "features", force: bool = False
) -> list[Path]:
    """Write ``session``'s descriptors to ``out`` (module doc); returns the files written.
    ``what`` is the descriptor hloc reads (``global_descriptor``): ``features`` or ``scores``."""
    outputs = export_outputs(Path(out))
    for path in outputs:
        check_output_path(path, force=force)
    suffix = Path(out).suffix.lower()
    if suffix in HDF5_SUFFIXES:
        _write_hdf5(session, Path(out), what, force)
    elif suffix == ".npz":
        _write_npz(session, Path(out), what, force)
    else:
        _write_npy(session, outputs, what, force)
    return outputs
