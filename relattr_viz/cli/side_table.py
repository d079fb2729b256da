"""Side information in the tables: the ``B/img`` column, the ``†`` marker of a transductive fit
that can index the database, and a compact table of what each method holds besides its codes.

Within 80 columns. Byte counts are compact (``336K``, ``6.1M``); the results file has them exact.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from relattr_viz.localization.methods import method_spec

if TYPE_CHECKING:
    from rich.table import Table

__all__ = ["MARK", "compact_bytes", "marked", "side_notes", "side_table"]

#: after a method's name: fit on the evaluated database and able to index it (a reference only)
MARK = " †"

_PARTS = {
    "pca_mean": "mean",
    "pca_components": "basis",
    "rotation": "rotation",
    "centroids": "centroids",
    "sq_ranges": "ranges",
    "prototypes": "prototypes",
    "model": "model",
}


def compact_bytes(n: float) -> str:
    """At most 5 characters: ``27``, ``2,806``, ``25.0K``, ``336K``, ``6.1M``."""
    if n < 10_000:
        return f"{n:,.0f}" if n >= 100 or n == int(n) else f"{n:.1f}"
    for unit, scale in (("K", 1e3), ("M", 1e6), ("G", 1e9)):
        v = n / scale
        if v < 100:
            return f"{v:.1f}{unit}"
        if v < 1000:
            return f"{v:.0f}{unit}"
    return f"{n / 1e12:.0f}T"


def marked(label: str, side: Mapping[str, Any] | None) -> str:
    """``label`` with :data:`MARK` when its fit is transductive and flagged."""
    return label + MARK if side is not None and side.get("flag") else label


def side_table(side: Mapping[str, Mapping[str, Any]], labels: Mapping[str, str]) -> Table | None:
    """One row per method shown (``labels``) that holds side information: its code bytes, side
    bytes, bytes per image with them spread over the database, what the fit saw, the parts."""
    from rich.table import Table

    rows = [(m, s) for m, s in side.items() if m in labels and s["side_bytes"]]
    if not rows:
        return None
    n = next(iter(side.values()))["database_frames"]
    table = Table(
        title=f"side information (besides the codes), spread over {n} database frames",
        box=None,
        padding=(0, 0, 0, 1),
        pad_edge=False,
    )
    for col in ("method", "code B", "side B", "B/img", "fit", "parts"):
        table.add_column(col, justify="left" if col in ("method", "fit", "parts") else "right", no_wrap=True)
    for m, s in rows:
        code = method_spec(m).code
        fit = "-" if code is None else code.fit
        parts = "+".join(_PARTS.get(p, p) for p in s["side"])
        table.add_row(
            marked(labels[m], s),
            str(s["code_bytes"]),
            compact_bytes(s["side_bytes"]),
            compact_bytes(s["bytes_per_image"]),
            fit,
            parts,
        )
    return table


def side_notes(side: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The lines that say what the side columns count and what ``†`` means (none without side)."""
    if not side:
        return []
    backbone = max((s["shared"].get("backbone", 0) for s in side.values()), default=0)
    shared = f" ({compact_bytes(backbone)})" if backbone else ""
    notes = [
        "B/img: code bytes + side information / database frames. Side: codebooks,",
        "  rotations, PCA means and bases; BRS/RRS's prototypes and model heads; not the",
        f"  backbone that every method shares{shared}",
    ]
    if any(s.get("flag") for s in side.values()):
        notes.append(
            f"{MARK.strip()} : fit on the evaluated database, with fewer frames than its centroids or"
        )
        notes.append("  directions: it can index the database itself (a reference, never a verdict)")
    return notes
