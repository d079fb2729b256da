"""What the protocol runs on: one session's per-image arrays, and the context-aware strengths."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.localization.methods import Family, Kind, method_spec
from relattr_viz.localization.positives import PlaceSets

__all__ = ["ContextStrengths", "DescriptorSet", "check_inputs"]

#: ``context_strengths(query_features (Q, D), prototype_features (N, D)) -> (Q, M, N+1)``
ContextStrengths = Callable[[npt.NDArray[Any], npt.NDArray[Any]], npt.NDArray[Any]]


@dataclass
class DescriptorSet:
    """Per-image arrays of one session (database or queries); row ``i`` is image ``i``.

    ``classes`` is the place class (``-1`` = outside the grid: dropped, with a count).
    ``absolute`` and ``features`` may be ``None``; methods that need them then raise.
    ``names`` (optional, one per row) says where each image came from (a VPR file name,
    ``Cam5/<utime>.tiff``); rankings name their frames with it. ``places`` (optional, one set
    per row): the place ids that define the whole-database positives where the dataset gives
    them (:mod:`relattr_viz.localization.positives`). ``external`` (optional): descriptors
    computed elsewhere, by name, one row per image (``(n, d)``, any real dtype), ranked by the
    ``ext-<name>`` methods through :meth:`for_source`.
    """

    utime: npt.NDArray[np.int64]
    x: npt.NDArray[np.float64]
    y: npt.NDArray[np.float64]
    classes: npt.NDArray[np.int32]
    scores: npt.NDArray[np.float32]
    absolute: npt.NDArray[np.float32] | None = None
    features: npt.NDArray[np.float16] | None = None
    names: tuple[str, ...] | None = None
    places: PlaceSets | None = None
    external: Mapping[str, npt.NDArray[Any]] | None = None

    def __post_init__(self) -> None:
        n = int(np.asarray(self.classes).shape[0]) if np.asarray(self.classes).ndim == 1 else -1
        if n < 0:
            raise DatasetError(f"classes must be 1-D, got shape {np.asarray(self.classes).shape}")
        for name in ("utime", "x", "y"):
            arr = np.asarray(getattr(self, name))
            if arr.shape != (n,):
                raise DatasetError(f"{name} has shape {arr.shape}, expected ({n},) like classes")
        for name in ("scores", "absolute", "features"):
            val = getattr(self, name)
            if val is None:
                continue
            arr = np.asarray(val)
            if arr.ndim != 2 or arr.shape[0] != n:
                raise DatasetError(f"{name} has shape {arr.shape}, expected ({n}, k) like classes")
        if self.names is not None and len(self.names) != n:
            raise DatasetError(f"names has {len(self.names)} entries, expected {n} like classes")
        if self.places is not None and len(self.places) != n:
            raise DatasetError(f"places has {len(self.places)} rows, expected {n} like classes")
        for key, vectors in (self.external or {}).items():
            arr = np.asarray(vectors)
            if arr.ndim != 2 or arr.shape[0] != n or arr.dtype.kind != "f":
                raise DatasetError(
                    f"external descriptor {key} has shape {arr.shape} ({arr.dtype}), "
                    f"expected ({n}, d) floats like classes"
                )

    def for_source(self, source: str | None) -> DescriptorSet:
        """This set as the methods of ``source`` see it: itself for None (the session's own
        arrays), else a copy whose ``features`` are the imported descriptor ``source``."""
        if source is None:
            return self
        if self.external is None or source not in self.external:
            raise ConfigError(f"ext-{source} needs the imported descriptor {source} in both sets")
        return dataclasses.replace(self, features=self.external[source], external=None)

    def name(self, row: int) -> str:
        """Where image ``row`` came from (its utime as text when the set has no names)."""
        return self.names[row] if self.names is not None else str(int(self.utime[row]))

    def __len__(self) -> int:
        return int(np.asarray(self.classes).shape[0])


def check_inputs(database: DescriptorSet, queries: DescriptorSet, methods: tuple[str, ...]) -> None:
    """Both sets are non-empty, agree on the attributes, and hold what ``methods`` need."""
    for name, ds in (("database", database), ("queries", queries)):
        if len(ds) == 0:
            raise DatasetError(f"the {name} descriptor set is empty")
    if np.asarray(database.scores).shape[1] != np.asarray(queries.scores).shape[1]:
        raise DatasetError(
            f"database scores have {np.asarray(database.scores).shape[1]} attributes, "
            f"queries {np.asarray(queries.scores).shape[1]}"
        )
    specs = [method_spec(m) for m in methods]
    needs_abs = any(s.family is Family.ABSOLUTE for s in specs)
    if needs_abs and (database.absolute is None or queries.absolute is None):
        raise ConfigError("abs-brs/abs-rrs need absolute attributes in both descriptor sets")
    for source in dict.fromkeys(s.source for s in specs if s.source is not None):
        dims = [int(np.asarray(ds.for_source(source).features).shape[1]) for ds in (database, queries)]
        if dims[0] != dims[1]:
            raise DatasetError(
                f"the imported descriptor {source} has {dims[0]} dimensions in the database, "
                f"{dims[1]} in the queries"
            )
    needs_feat = any(s.kind is Kind.L2 and s.source is None for s in specs)
    if needs_feat and (database.features is None or queries.features is None):
        raise ConfigError("nn-feature needs features in both descriptor sets")
