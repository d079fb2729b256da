"""The localization methods as typed records: what strengths each ranks and how it measures distance.

See :mod:`relattr_viz.localization` for the table of methods and their descriptor sizes. The
equal-bytes baselines (:data:`CODE_METHODS`) are codes of the feature vector
(:mod:`relattr_viz.codes`) named ``<scheme>-<size>-<fit>``: the size tag says whose size the
code takes, exactly (``brs``: BRS's ``ceil(M/2)`` bytes, ``rrs``: RRS's ``ceil(M(N+1)/2)``, derived
from the run's M and N), the fit tag what it was fit on (``map``: the database session's
features, transductive: an upper reference; ``osr``: the OSR training images, stored in the model
file; ``session``: another converted session named by ``--fit-session``, e.g. ``pq-brs-session``,
disjoint from the evaluated database and queries).

External descriptors (computed elsewhere and imported, :mod:`relattr_viz.runs.external`) are
methods too: ``ext-<name>`` ranks by exact L2 on the imported vectors, and
``ext-<name>-<scheme>-<size>-map`` is an equal-bytes code of them fit on the database, exactly as
the ``-map`` codes of the backbone (``size``: ``brs``, ``rrs`` or ``<b>B``). Their
:attr:`MethodSpec.source` names the vectors they read (:meth:`DescriptorSet.for_source
<relattr_viz.localization.inputs.DescriptorSet.for_source>`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from relattr_viz.errors import ConfigError, option_flag

__all__ = [
    "ALL_METHODS",
    "CODE_METHODS",
    "DEFAULT_METHODS",
    "EXTERNAL_NAME",
    "FIT_ON",
    "KNOWN_FORMS",
    "MAX_SIZED_BYTES",
    "METHODS",
    "METHOD_GROUPS",
    "PAPER_METHODS",
    "CodeMethod",
    "Family",
    "Kind",
    "MethodSpec",
    "check_ranked",
    "external_methods",
    "is_method",
    "method_spec",
    "unknown_methods",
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
    CODE = "code"  # a fitted compact code of the feature vector (relattr_viz.codes)
    CHANCE = "chance"


#: what the ``fit`` tag of a code method means (written to the results file): ``map`` the
#: evaluated database itself (transductive), ``osr`` the OSR training images of the model file,
#: ``session`` another converted session named by ``--fit-session`` (disjoint from both)
FIT_ON = {"map": "database session", "osr": "OSR training images", "session": "another session"}


@dataclass(frozen=True)
class CodeMethod:
    """Which code a ``Kind.CODE`` method scores: scheme (a :class:`relattr_viz.codes.Scheme`
    value), whose size it takes (``brs``, ``rrs``, ``feature``: the scheme's own, or a number of
    bytes in digits for a sized code) and fit."""

    scheme: str
    size: str
    fit: str


@dataclass(frozen=True)
class MethodSpec:
    name: str
    family: Family
    kind: Kind
    code: CodeMethod | None = None
    #: the imported descriptor whose vectors the method ranks (``ext-<source>...``); None: the
    #: session's own arrays
    source: str | None = None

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
        *(
            MethodSpec(f"{scheme}-{size}-{fit}", Family.FEATURE, Kind.CODE, CodeMethod(scheme, size, fit))
            for size in ("brs", "rrs")
            for fit in ("map", "osr")
            for scheme in ("pca-sign", "itq", "pq")
        ),
        MethodSpec("nn-feature", Family.FEATURE, Kind.L2),
        MethodSpec("nn-feature-int8", Family.FEATURE, Kind.CODE, CodeMethod("int8", "feature", "map")),
        MethodSpec("chance", Family.NONE, Kind.CHANCE),
    )
}
ALL_METHODS: tuple[str, ...] = tuple(METHODS)
#: the methods that score a fitted code of the feature vector
CODE_METHODS: tuple[str, ...] = tuple(n for n, s in METHODS.items() if s.kind is Kind.CODE)
#: the paper's methods and the references (nn-feature, chance): ``--methods paper``
PAPER_METHODS: tuple[str, ...] = tuple(n for n in ALL_METHODS if n not in CODE_METHODS)
#: what runs when no method is named: the yardstick. BRS and RRS, each beside the equal-bytes
#: code of its size fit on data disjoint from the evaluated database (PQ on the OSR training
#: images, the best scheme at both sizes) and the same code fit on the database itself (the
#: transductive upper reference), then nn-feature and chance. Run without code fits of OSR (a
#: model file without them, or another N than they were fit for), the ``-osr`` ones are left out
#: and said so (:func:`relattr_viz.localization.codebook.default_methods`).
DEFAULT_METHODS: tuple[str, ...] = (
    "brs",
    "pq-brs-osr",
    "pq-brs-map",
    "rrs",
    "pq-rrs-osr",
    "pq-rrs-map",
    "nn-feature",
    "chance",
)
#: names that stand for several methods in a method list (``--methods paper,codes``)
METHOD_GROUPS: dict[str, tuple[str, ...]] = {
    "all": ALL_METHODS,
    "default": DEFAULT_METHODS,
    "paper": PAPER_METHODS,
    "codes": CODE_METHODS,
    "codes-map": tuple(n for n in CODE_METHODS if n.endswith("-map")),
    "codes-osr": tuple(n for n in CODE_METHODS if n.endswith("-osr")),
    #: fit on ``--fit-session``'s features; not in ``all``, since they need that option
    "codes-session": tuple(
        f"{scheme}-{size}-session" for size in ("brs", "rrs") for scheme in ("pca-sign", "itq", "pq")
    ),
}


#: the largest size of a sized code method (``<scheme>-<b>B-<fit>``), as :mod:`relattr_viz.codes` fits
MAX_SIZED_BYTES = 64
_SIZED = re.compile(r"(pca-sign|itq|pq)-([1-9][0-9]?)B-(map|osr|session)")
_SESSION = re.compile(r"(pca-sign|itq|pq)-(brs|rrs)-(session)")


def _sized_code(name: str) -> MethodSpec | None:
    """``<scheme>-<b>B-<fit>`` (e.g. ``pq-8B-map``): a code of exactly ``b`` bytes, 1 to 64 (the
    frontier's sweep), and ``<scheme>-<brs|rrs>-session`` (fit on ``--fit-session``); neither is
    listed in :data:`ALL_METHODS`."""
    match = _SIZED.fullmatch(name) or _SESSION.fullmatch(name)
    if match is None or (match.group(2).isdigit() and int(match.group(2)) > MAX_SIZED_BYTES):
        return None
    scheme, size, fit = match.groups()
    return MethodSpec(name, Family.FEATURE, Kind.CODE, CodeMethod(scheme, size, fit))


#: the name of an imported descriptor (``ext-<name>``): a letter or digit, then up to 31 letters,
#: digits or underscores (no dash, so that ``ext-<name>-pq-brs-map`` reads one way)
EXTERNAL_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_]{0,31}")
_EXTERNAL = re.compile(rf"ext-({EXTERNAL_NAME.pattern})(?:-(pca-sign|itq|pq)-(brs|rrs|[1-9][0-9]?B)-map)?")


def _external(name: str) -> MethodSpec | None:
    """``ext-<name>`` (exact L2 on the imported vectors) and ``ext-<name>-<scheme>-<size>-map``
    (a code of them fit on the database)."""
    match = _EXTERNAL.fullmatch(name)
    if match is None:
        return None
    source, scheme, size = match.groups()
    if scheme is None:
        return MethodSpec(name, Family.FEATURE, Kind.L2, source=source)
    if size.endswith("B"):
        size = size[:-1]
        if int(size) > MAX_SIZED_BYTES:
            return None
    return MethodSpec(name, Family.FEATURE, Kind.CODE, CodeMethod(scheme, size, "map"), source=source)


def external_methods(source: str) -> tuple[str, ...]:
    """The methods one imported descriptor adds to a run: ``ext-<source>`` and its codes at BRS's
    and RRS's sizes, fit on the database (PCA-sign, ITQ, PQ)."""
    codes = (f"ext-{source}-{s}-{z}-map" for z in ("brs", "rrs") for s in ("pca-sign", "itq", "pq"))
    return (f"ext-{source}", *codes)


def is_method(name: str) -> bool:
    """Whether ``name`` is a method: one of the table's, a sized code, or an imported one's."""
    return name in METHODS or _sized_code(name) is not None or _external(name) is not None


#: a name of the sized form at any size (``pq-1000000B-map``, ``ext-x-pq-99B-map``), to say why
#: it is no method
_ANY_SIZE = re.compile(rf"(?:ext-{EXTERNAL_NAME.pattern}-)?(?:pca-sign|itq|pq)-([0-9]+)B-(?:map|osr|session)")
#: the methods a name may be, beside the table's: the forms of a code of the feature, and an
#: imported descriptor's
KNOWN_FORMS = (
    "<pca-sign|itq|pq>-<brs|rrs>-session (fit on --fit-session), codes of exactly b bytes as "
    f"<pca-sign|itq|pq>-<b>B-<map|osr|session> with b = 1..{MAX_SIZED_BYTES}, and "
    f"ext-<name>[-<pca-sign|itq|pq>-<brs|rrs|<b>B>-map] for a descriptor imported with {option_flag('ext')}"
)


def _shown(name: str) -> str:
    return name if len(name) <= 40 else name[:37] + "..."


def unknown_methods(names: Sequence[str]) -> str:
    """Why ``names`` (none of them a method) are refused, and what is known: a name of the sized
    form says its size is out of range; a long list names its first three."""
    for name in names:
        match = _ANY_SIZE.fullmatch(name)
        if match is not None:
            return (
                f"unknown method {_shown(name)}: a sized code <pca-sign|itq|pq>-<b>B-<map|osr|session> "
                f"is of b = 1..{MAX_SIZED_BYTES} bytes, not {_shown(match.group(1))}"
            )
    listed = ", ".join(_shown(n) for n in names[:3]) + (
        f" and {len(names) - 3} more" if len(names) > 3 else ""
    )
    return f"unknown method(s) {listed}; known: {', '.join(ALL_METHODS)}, {KNOWN_FORMS}"


def method_spec(name: str) -> MethodSpec:
    """The method called ``name``; ConfigError naming the known ones otherwise."""
    spec = METHODS.get(name) or _sized_code(name) or _external(name)
    if spec is None:
        raise ConfigError(unknown_methods([name]))
    return spec


def check_ranked(name: str, verb: str = "show") -> MethodSpec:
    """The method ``name``, which must rank the database (the one check that chance cannot)."""
    spec = method_spec(name)
    if not spec.ranked:
        raise ConfigError(f"the chance method has no ranking to {verb}")
    return spec
