"""What the protocol runs on: one session's per-image arrays, and the context-aware strengths."""

from __future__ import annotations

from collections.abc import Callable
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
    them (:mod:`relattr_viz.localization.positives`).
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
    needs_feat = any(s.kind is Kind.L2 for s in specs)
    if needs_feat and (database.features is None or queries.features is None):
        raise ConfigError("nn-feature needs features in both descriptor sets")
