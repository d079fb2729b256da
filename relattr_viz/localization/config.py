"""The numbers that define a localization experiment (written next to every result)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

from relattr_viz.errors import ConfigError
from relattr_viz.limits import MAX_PROTOTYPES, MAX_TOP_K, MAX_TRIALS
from relattr_viz.localization.methods import (
    ALL_METHODS,
    DEFAULT_METHODS,
    KNOWN_FORMS,
    is_method,
    unknown_methods,
)

__all__ = [
    "METRIC_KS",
    "PR_RECALL_LEVELS",
    "RECALL_CURVE_KS",
    "RECALL_KS",
    "ProtocolConfig",
    "WholeDatabaseConfig",
    "check_trial_index",
]

#: Recall@K of the class protocol (a hit: a database frame of the query's place class)
RECALL_KS: tuple[int, int] = (1, 5)
#: Recall@K in metric space (a hit: a database frame within ``positive_radius`` metres)
METRIC_KS: tuple[int, ...] = (1, 5, 10, 20)
#: the whole-database protocol's Recall@N curve (the VPR figure: N = 1..100)
RECALL_CURVE_KS: tuple[int, ...] = tuple(range(1, 101))
#: the recall levels 0, 0.01, ..., 1 of the whole-database PR curve's interpolated precision
PR_RECALL_LEVELS: tuple[float, ...] = tuple(i / 100 for i in range(101))
#: the VPR convention for a correct match, in metres
DEFAULT_POSITIVE_RADIUS = 25.0
#: the longest radius accepted (metres); beyond it every frame of a campus is "correct"
MAX_POSITIVE_RADIUS = 100_000.0


def check_trial_index(trial: int, trials: int) -> None:
    """The one check that a trial index belongs to a run of ``trials`` trials."""
    if not 0 <= trial < trials:
        raise ConfigError(f"trial {trial} is not in this run's trials 0..{trials - 1}")


@dataclass(frozen=True)
class ProtocolConfig:
    """Numbers that define a localization experiment (written next to every result)."""

    trials: int = 100
    classes: int = 8
    prototypes: int = 8
    seed: int = 0
    methods: tuple[str, ...] = DEFAULT_METHODS
    top_k: int = 5
    query_block: int = 256
    positive_radius: float = DEFAULT_POSITIVE_RADIUS

    def __post_init__(self) -> None:
        if not 1 <= self.trials <= MAX_TRIALS:
            raise ConfigError(f"must be in 1..{MAX_TRIALS}, got {self.trials}", option="trials")
        if self.classes < 1:
            raise ConfigError(f"must be >= 1, got {self.classes}", option="classes")
        if self.prototypes < 1:
            raise ConfigError(f"must be >= 1, got {self.prototypes}", option="prototypes")
        if self.prototypes > MAX_PROTOTYPES:
            raise ConfigError(
                f"= {self.prototypes} do not fit 4-bit ranks (at most {MAX_PROTOTYPES})", option="prototypes"
            )
        if self.seed < 0:
            raise ConfigError(f"must be >= 0, got {self.seed}", option="seed")
        if not 1 <= self.top_k <= MAX_TOP_K:
            raise ConfigError(f"must be in 1..{MAX_TOP_K}, got {self.top_k}", option="top_k")
        if self.query_block < 1:
            raise ConfigError(f"query_block must be >= 1, got {self.query_block}")
        if not 0.0 < self.positive_radius <= MAX_POSITIVE_RADIUS:  # also refuses NaN
            raise ConfigError(
                f"must be a distance in metres in (0, {MAX_POSITIVE_RADIUS:g}], got {self.positive_radius}",
                option="positive_radius",
            )
        self._check_methods()

    def _check_methods(self) -> None:
        if not self.methods:
            raise ConfigError(
                f"methods is empty; name at least one of {', '.join(ALL_METHODS)}, {KNOWN_FORMS}"
            )
        unknown = [m for m in self.methods if not is_method(m)]
        if unknown:
            raise ConfigError(unknown_methods(unknown))
        twice = sorted(m for m, n in Counter(self.methods).items() if n > 1)
        if twice:
            raise ConfigError(f"methods are listed twice: {', '.join(twice[:3])}")

    def to_dict(self) -> dict[str, Any]:
        """The protocol: every number the results depend on (display and execution options apart)."""
        return {
            "trials": self.trials,
            "classes": self.classes,
            "prototypes": self.prototypes,
            "seed": self.seed,
            "methods": list(self.methods),
            "recall_ks": list(RECALL_KS),
            "metric_recall_ks": list(METRIC_KS),
            "positive_radius_m": self.positive_radius,
        }

    def display_dict(self) -> dict[str, Any]:
        """Options of what is shown (the recording's matches per query), not of the results."""
        return {"top_k": self.top_k}

    def execution_dict(self) -> dict[str, Any]:
        """Options of how the run is computed; the results do not depend on them."""
        return {"query_block": self.query_block}


@dataclass(frozen=True)
class WholeDatabaseConfig:
    """The whole-database protocol's own number (:mod:`relattr_viz.localization.wholedb`); the
    rest (prototypes N, seed, methods, radius, query block) is the run's :class:`ProtocolConfig`."""

    draws: int = 10

    def __post_init__(self) -> None:
        if not 1 <= self.draws <= MAX_TRIALS:
            raise ConfigError(f"must be in 1..{MAX_TRIALS}, got {self.draws}", option="draws")
