"""The localization methods as typed records: what strengths each ranks and how it measures distance.

See :mod:`relattr_viz.localization` for the table of methods and their descriptor sizes.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from relattr_viz.errors import ConfigError

__all__ = [
    "ALL_METHODS",
    "METHODS",
    "Family",
    "Kind",
    "MethodSpec",
    "check_ranked",
    "method_spec",
]


class Family(Enum):
    """Which strengths a method ranks."""

    RELATIVE = "relative"  # the context-aware ranker's when given, else pointwise
    POINTWISE = "pointwise"  # S = s(p_i) - s(q) from the per-image scores
    ABSOLUTE = "absolute"  # a_k(p_i) - a_k(q) from the absolute attributes
    FEATURE = "feature"  # the full feature vector
    NONE = "none"  # chance: nothing


class Kind(Enum):
    """How a method turns descriptors into distances."""

    BRS = "brs"
    RRS = "rrs"
    STRENGTH = "strength"
    L2 = "l2"
    CHANCE = "chance"


@dataclass(frozen=True)
class MethodSpec:
    name: str
    family: Family
    kind: Kind

    @property
    def ranked(self) -> bool:
        """Whether the method ranks the database (chance does not)."""
        return self.kind is not Kind.CHANCE

    @property
    def uses_prototypes(self) -> bool:
        """Whether the method's distances depend on the prototype images (the relative and absolute
        strengths do; the full feature, chance and any code of the feature alone do not)."""
        return self.family in (Family.RELATIVE, Family.POINTWISE, Family.ABSOLUTE)


METHODS: dict[str, MethodSpec] = {
    spec.name: spec
    for spec in (
        MethodSpec("brs", Family.RELATIVE, Kind.BRS),
        MethodSpec("rrs", Family.RELATIVE, Kind.RRS),
        MethodSpec("rrs-strength", Family.RELATIVE, Kind.STRENGTH),
        MethodSpec("brs-pointwise", Family.POINTWISE, Kind.BRS),
        MethodSpec("rrs-pointwise", Family.POINTWISE, Kind.RRS),
        MethodSpec("rrs-strength-pointwise", Family.POINTWISE, Kind.STRENGTH),
        MethodSpec("abs-brs", Family.ABSOLUTE, Kind.BRS),
        MethodSpec("abs-rrs", Family.ABSOLUTE, Kind.RRS),
        MethodSpec("nn-feature", Family.FEATURE, Kind.L2),
        MethodSpec("chance", Family.NONE, Kind.CHANCE),
    )
}
ALL_METHODS: tuple[str, ...] = tuple(METHODS)


def method_spec(name: str) -> MethodSpec:
    """The method called ``name``; ConfigError naming the known ones otherwise."""
    spec = METHODS.get(name)
    if spec is None:
        raise ConfigError(f"unknown method {name}; known: {', '.join(ALL_METHODS)}")
    return spec


def check_ranked(name: str, verb: str = "show") -> MethodSpec:
    """The method ``name``, which must rank the database (the one check that chance cannot)."""
    spec = method_spec(name)
    if not spec.ranked:
        raise ConfigError(f"the chance method has no ranking to {verb}")
    return spec
