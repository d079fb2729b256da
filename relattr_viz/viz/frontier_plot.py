"""The compression frontier as a figure for a paper: accuracy against bytes per image, log axis.

Two panels side by side: the paper's class-protocol mAP and the whole-database Recall@1, each
against the bytes one image's descriptor takes (log 2 axis). One line per series of
:class:`~relattr_viz.localization.frontier.FrontierResults` (BRS and RRS over the number of
prototypes, each binary or PQ code over its size, the fixed-size methods), and chance as a
dashed line (it takes no bytes). Written as PNG and SVG through
:func:`~relattr_viz.atomic.atomic_write`, without dates, so one run writes the same bytes.

matplotlib is the optional ``plot`` extra; without it :class:`~relattr_viz.errors.ConfigError`
says how to install it.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

from relattr_viz.atomic import atomic_write
from relattr_viz.errors import ConfigError, option_flag
from relattr_viz.positive_kinds import LIST, PLACE

if TYPE_CHECKING:
    from relattr_viz.localization.frontier_types import FrontierPoint, FrontierResults

__all__ = [
    "FIGURE_SUFFIXES",
    "SERIES_COLOURS",
    "check_plotting",
    "pyplot",
    "save_figure",
    "write_frontier_figure",
]

#: the files one figure is written as
FIGURE_SUFFIXES = (".png", ".svg")

#: one colour per series, in order (Okabe-Ito's and Tol's colour-blind safe sets)
SERIES_COLOURS = (
    "#000000",
    "#E69F00",
    "#56B4E9",
    "#009E73",
    "#0072B2",
    "#D55E00",
    "#CC79A7",
    "#882255",
    "#117733",
    "#332288",
    "#AA4499",
    "#999933",
)
#: the series of imported descriptors (``ext-...``), drawn dashed in colours of their own (Tol's
#: vibrant set), so that none takes BRS's or RRS's
EXT_COLOURS = ("#CC3311", "#33BBEE", "#EE3377", "#EE7733", "#0077BB", "#009988")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "h", "<", ">", "p")


def pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend; ConfigError naming the ``plot`` extra without it."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - the extra is installed with [dev]
        raise ConfigError(
            "the frontier figure needs matplotlib: pip install 'relattr-viz[plot]' "
            f"(or leave the figure out with {option_flag('figure', negated=True)})"
        ) from exc
    return plt


def check_plotting() -> None:
    """Fail before any work when the figure cannot be drawn (matplotlib missing)."""
    pyplot()


def _values(p: FrontierPoint, which: str) -> tuple[float, float] | None:
    """A point's mean and std in one panel (None where that protocol did not score it)."""
    if which == "class":
        return p.class_map, p.class_map_std
    if p.whole_r1 is None:
        return None
    return p.whole_r1, p.whole_r1_std or 0.0


def _label_prototypes(ax: Any, pts: list[FrontierPoint], which: str, colour: str) -> None:
    """BRS/RRS: label the points of the smallest and largest N and the best one with their N (at
    BRS's one size, every N is a dot in one column; the labels say which is which)."""
    scored = [(p, v) for p in pts if (v := _values(p, which)) is not None]
    if len(scored) < 2:
        return
    chosen = {min(scored, key=lambda t: t[0].prototypes), max(scored, key=lambda t: t[0].prototypes)}
    chosen.add(max(scored, key=lambda t: (t[1][0], -t[0].prototypes)))
    for p, (mean, _std) in sorted(chosen, key=lambda t: t[0].prototypes):
        ax.annotate(
            f"N={p.prototypes}",
            (p.nbytes, mean),
            xytext=(5, 0),
            textcoords="offset points",
            fontsize=6,
            color=colour,
            va="center",
        )


def _panel(ax: Any, results: FrontierResults, which: str, title: str) -> None:
    own = [name for name, _pts in results.series() if not name.startswith("ext-")]
    ext = [name for name, _pts in results.series() if name.startswith("ext-")]
    for i, (name, pts) in enumerate(results.series()):
        imported = name.startswith("ext-")
        at = ext.index(name) if imported else own.index(name)
        palette = EXT_COLOURS if imported else SERIES_COLOURS
        colour, marker = palette[at % len(palette)], _MARKERS[i % len(_MARKERS)]
        scored = [(p.nbytes, v) for p in pts if (v := _values(p, which)) is not None]
        if not scored:
            continue
        xs = [x for x, _v in scored]
        ys = [v[0] for _x, v in scored]
        err = [v[1] for _x, v in scored]
        style = ("--" if imported else "-") if len(set(xs)) > 1 else ""
        ax.errorbar(
            xs,
            ys,
            yerr=err if any(e > 0 for e in err) else None,
            fmt=style,
            color=colour,
            marker=marker,
            markersize=4,
            linewidth=1.2,
            elinewidth=0.6,
            capsize=2,
            alpha=0.9,
            label=name,
        )
        if any(p.method in ("brs", "rrs") for p in pts):
            _label_prototypes(ax, pts, which, colour)
    chance = results.chance_map if which == "class" else results.chance_r1
    if chance is not None:
        ax.axhline(chance, color="#777777", linestyle="--", linewidth=1.0, label="chance (0 B)")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("bytes per image (log scale)")
    ylabel = "mAP (class protocol)" if which == "class" else "Recall@1 (whole database)"
    spread = "trials" if which == "class" else "prototype draws"
    ax.set_ylabel(f"{ylabel}, bars: \u00b1 std over {spread}", fontsize=8)
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", linewidth=0.3, alpha=0.6)
    ax.set_ylim(bottom=0.0)


def write_frontier_figure(
    stem: Path, results: FrontierResults, title: str, force: bool = False
) -> list[Path]:
    """Draw the panels and write ``stem`` + ``.png`` and ``.svg``; returns the files written."""
    plt = pyplot()
    has_whole = any(p.whole_r1 is not None for p in results.points)
    panels = 2 if has_whole else 1
    width = 5.0 * panels + 2.2
    fig, axes = plt.subplots(1, panels, figsize=(width, 4.2), squeeze=False)
    _panel(axes[0][0], results, "class", "paper's class protocol (mAP)")
    if has_whole:
        radius = results.config.protocol.positive_radius
        within = {PLACE: "same place", LIST: "ground-truth lists"}.get(results.positives, f"{radius:g} m")
        _panel(axes[0][1], results, "whole", f"whole-database protocol (R@1, {within})")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=7, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0 - 2.0 / width, 0.95))
    return save_figure(plt, fig, stem, force)


def save_figure(plt: Any, fig: Any, stem: Path, force: bool = False) -> list[Path]:
    """Write ``fig`` as ``stem`` + ``.png`` and ``.svg`` (atomically, without dates, so the same
    figure gives the same bytes) and close it; returns the files written."""
    written: list[Path] = []
    try:
        for suffix in FIGURE_SUFFIXES:
            buf = io.BytesIO()
            # no dates in the files: the same results give the same bytes
            meta = {"Date": None} if suffix == ".svg" else {"Software": None}
            with plt.rc_context({"svg.hashsalt": "relattr-viz"}):  # the SVG's ids, fixed
                fig.savefig(buf, format=suffix[1:], dpi=200, metadata=meta)
            out = stem.with_suffix(suffix)
            with atomic_write(out, force=force) as fh:
                fh.write(buf.getvalue())
            written.append(out)
    finally:
        plt.close(fig)
    return written
