"""The stable Python surface of relattr-viz: everything a script needs, importable from here.

Sessions (from ``relattr-viz convert``):

- :func:`load_session` — a converted session: ``.descriptors`` (a :class:`DescriptorSet`: per
  frame ``utime``, positions ``x``, ``y``, place ``classes``, attribute ``scores``, ``absolute``
  attributes, backbone ``features``, ``names``, ``places``), ``.name(row)``, ``.jpeg(rows)``
  (the images), ``.latlon()``, ``.grid``.
- :func:`with_descriptor` — a descriptor set with vectors of your own added under a name, ranked
  by the methods ``ext-<name>`` (exact L2) and ``ext-<name>-<scheme>-<size>-map`` (its codes).
- :func:`read_descriptors` / :func:`export_session` — descriptor files in hloc's HDF5, ``.npz``
  or ``.npy`` + names (what ``--ext`` reads and ``relattr-viz export`` writes).

Protocols, on arrays (no files):

- :func:`run_class_protocol` — the paper's protocol (``ProtocolConfig``: trials, classes, N,
  seed, methods), returning :class:`LocalizationResults` (``.summary[method]["map_mean"]`` ...).
- :func:`run_whole_database` — the VPR whole-database protocol (Recall@N, AUC-PR, ...).

Codes:

- :func:`fit_code` — fit a PCA-sign, ITQ or PQ code of ``nbytes`` bytes on training vectors;
  :func:`score_code` — fit on the database, encode both sets, return the distance matrix.

Every function raises the package's own exceptions (:mod:`relattr_viz.errors`); the worked
example is ``docs/api.md``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, DatasetError, RelattrError
from relattr_viz.localization.config import ProtocolConfig, WholeDatabaseConfig
from relattr_viz.localization.inputs import DescriptorSet
from relattr_viz.localization.methods import EXTERNAL_NAME, external_methods

if TYPE_CHECKING:
    from relattr_viz.codes import EncodedSet, FittedCode
    from relattr_viz.localization.results import LocalizationResults
    from relattr_viz.localization.wholedb import WholeDatabaseResults
    from relattr_viz.runs.descriptor_files import DescriptorFile
    from relattr_viz.runs.sessions import LoadedSession

__all__ = [
    "ConfigError",
    "DatasetError",
    "DescriptorSet",
    "ProtocolConfig",
    "RelattrError",
    "WholeDatabaseConfig",
    "export_session",
    "external_methods",
    "fit_code",
    "load_session",
    "read_descriptors",
    "run_class_protocol",
    "run_whole_database",
    "score_code",
    "with_descriptor",
]


def load_session(path: Path | str) -> LoadedSession:
    """One converted session (an MCAP or a rosbag2 folder from ``relattr-viz convert``)."""
    from relattr_viz.runs.sessions import load_session as load

    return load(Path(path))


def with_descriptor(descriptors: DescriptorSet, name: str, vectors: npt.ArrayLike) -> DescriptorSet:
    """``descriptors`` with ``vectors`` (one float row per image) added as the descriptor
    ``name``: give both sets one and the methods :func:`external_methods(name) <external_methods>`
    rank them."""
    if EXTERNAL_NAME.fullmatch(name) is None:
        raise ConfigError(f"descriptor name {name!r}: 1 to 32 letters, digits or underscores")
    arr = np.asarray(vectors)
    if arr.dtype.kind in "iu":
        arr = arr.astype(np.float32)
    if arr.ndim != 2 or not np.isfinite(arr).all():
        raise DatasetError(
            f"descriptor {name}: expected a finite (images, dimensions) matrix, got {arr.shape}"
        )
    return dataclasses.replace(descriptors, external={**(descriptors.external or {}), name: arr})


def read_descriptors(path: Path | str) -> DescriptorFile:
    """A descriptor file (hloc's ``.h5``, ``.npz``, or ``.npy`` with ``.names.txt``): its
    ``names`` and ``vectors``."""
    from relattr_viz.runs.descriptor_files import read_descriptor_file

    return read_descriptor_file(Path(path))


def export_session(
    session: LoadedSession, out: Path | str, descriptor: str = "features", force: bool = False
) -> list[Path]:
    """Write ``session``'s descriptors, positions and place ids to ``out`` (by its suffix: hloc's
    ``.h5``, ``.npz``, ``.npy``); returns the files written."""
    from relattr_viz.runs.export import export_session as export

    return export(session, Path(out), descriptor, force)


def run_class_protocol(
    database: DescriptorSet, queries: DescriptorSet, config: ProtocolConfig | None = None, **options: Any
) -> LocalizationResults:
    """The paper's class protocol (:func:`relattr_viz.localization.run_protocol`; ``options``
    are its keywords: ``workers``, ``rankings``, ``code_fits`` ...)."""
    from relattr_viz.localization.run import run_protocol

    return run_protocol(database, queries, config or ProtocolConfig(), **options)


def run_whole_database(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig | None = None,
    whole: WholeDatabaseConfig | None = None,
    **options: Any,
) -> WholeDatabaseResults:
    """The VPR whole-database protocol (:func:`relattr_viz.localization.wholedb.run_whole_database`;
    ``options``: ``workers``, ``codes`` (a class run's ``codebook``, to reuse its fits) ...)."""
    from relattr_viz.localization.wholedb import run_whole_database as run

    return run(database, queries, config or ProtocolConfig(), whole or WholeDatabaseConfig(), **options)


def fit_code(scheme: str, nbytes: int, train: npt.ArrayLike, seed: int = 0) -> FittedCode:
    """A ``pca-sign``, ``itq`` or ``pq`` code of ``nbytes`` bytes per image (``int8``: 0) fit on
    ``train`` ``(n, d)`` without labels; seeded, identical on any machine."""
    from relattr_viz.codes import fit_code as fit

    return fit(scheme, nbytes, train, seed=seed)


def score_code(
    scheme: str, nbytes: int, database: npt.ArrayLike, queries: npt.ArrayLike, seed: int = 0
) -> tuple[EncodedSet, npt.NDArray[Any]]:
    """Fit a code on ``database``, encode both sets, and return them with the ``(queries,
    database)`` distance matrix (lower = more alike)."""
    from relattr_viz.codes import score_code as score

    return score(scheme, nbytes, database, queries, seed=seed)
