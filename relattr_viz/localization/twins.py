"""Methods that are the same method: the ``-pointwise`` rows of a model without a context ranker.

``brs``, ``rrs`` and ``rrs-strength`` rank the context-aware ranker's strengths when the model
has one, else the per-image (pointwise) ones; their ``-pointwise`` twins always rank the
pointwise ones. Without a context-aware ranker each pair is one method twice, with identical
figures. The printed tables, the results file's summary and the recording then show one row per
distinct method: a ``-pointwise`` method whose twin also ran is *folded* into it (and said so);
one that ran without its twin is shown as the alias it is (``brs-pointwise (= brs)``). A model
with a context-aware ranker keeps every row.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

__all__ = ["POINTWISE_TWINS", "aliases", "fold_note", "folded", "label", "unfolded"]

#: each ``-pointwise`` method and the method it equals when there is no context-aware ranker
POINTWISE_TWINS: Mapping[str, str] = {
    "brs-pointwise": "brs",
    "rrs-pointwise": "rrs",
    "rrs-strength-pointwise": "rrs-strength",
}


def folded(methods: Sequence[str], context_aware: bool) -> dict[str, str]:
    """``pointwise -> twin`` for each ``-pointwise`` method of ``methods`` whose twin also ran
    (empty with a context-aware ranker: then they differ)."""
    if context_aware:
        return {}
    return {p: t for p, t in POINTWISE_TWINS.items() if p in methods and t in methods}


def aliases(methods: Sequence[str], context_aware: bool) -> dict[str, str]:
    """``pointwise -> twin`` for each ``-pointwise`` method that ran without its twin (it is the
    twin under another name)."""
    if context_aware:
        return {}
    return {p: t for p, t in POINTWISE_TWINS.items() if p in methods and t not in methods}


def unfolded(methods: Sequence[str], context_aware: bool) -> tuple[str, ...]:
    """``methods`` without the folded ones: one entry per distinct method, in run order."""
    gone = folded(methods, context_aware)
    return tuple(m for m in methods if m not in gone)


def label(method: str, methods: Sequence[str], context_aware: bool) -> str:
    """``method``'s row name: ``brs-pointwise (= brs)`` for an alias, else the method itself."""
    twin = aliases(methods, context_aware).get(method)
    return f"{method} (= {twin})" if twin is not None else method


def fold_note(methods: Sequence[str], context_aware: bool) -> tuple[str, ...]:
    """The lines (each within 80 columns) that say which rows were folded or are aliases, and
    why; none when no row was."""
    pairs = [f"{p} = {t}" for p, t in folded(methods, context_aware).items()]
    pairs += [f"{p} = {t}" for p, t in aliases(methods, context_aware).items()]
    if not pairs:
        return ()
    return ("no context-aware ranker, so each pointwise method is its twin (one row each):", ", ".join(pairs))
