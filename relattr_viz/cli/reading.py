"""The reading under the table: BRS and RRS against the best code of their bytes, fit on data
disjoint from the evaluated database. A ``-map`` fit is transductive and never enters it."""

from __future__ import annotations

from typing import TYPE_CHECKING

from relattr_viz.localization.methods import method_spec

if TYPE_CHECKING:
    from relattr_viz.runs.localize import LocalizeRun

__all__ = ["reading_notes"]


def reading_notes(run: LocalizeRun) -> list[str]:
    """Two lines per paper method with equal-bytes codes in the run: its class mAP beside the best
    disjoint code of its size, and the paired verdict on the same trials (the run's paired
    comparison: ``>``, ``<`` or within noise; without one, in how many trials it scores higher)."""
    res = run.results
    side = run.side_information
    notes: list[str] = []
    for paper in ("brs", "rrs"):
        if paper not in res.summary:
            continue
        sized = [m for m in res.summary if (c := method_spec(m).code) is not None and c.size == paper]
        if not sized:
            continue
        nbytes = int(res.summary[paper]["bytes_per_descriptor"])
        disjoint = [m for m in sized if not side.get(m, {}).get("transductive", True)]
        notes.append(f"reading at {nbytes} B (codes fit on disjoint data; -map fits give no verdict):")
        if not disjoint:
            notes.append(f"  no code of {nbytes} B fit on disjoint data ran: no verdict")
            continue
        best = max(disjoint, key=lambda m: res.summary[m]["map_mean"])
        ahead = sum(t.metrics[paper].map > t.metrics[best].map for t in res.trials)
        of = f" (best of {len(disjoint)})" if len(disjoint) > 1 else ""
        pair = [c for c in run.paired if (c.first, c.second, c.metric) == (paper, best, "map")]
        word = pair[0].verdict if pair else f"{paper} higher in {ahead}/{len(res.trials)} trials"
        notes.append(
            f"  {paper} {res.summary[paper]['map_mean']:.3f} vs {best} {res.summary[best]['map_mean']:.3f}"
            f"{of}: {word}"
        )
    return notes
