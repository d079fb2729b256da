"""The fit-codes stage: equal-bytes codes fit on the OSR training images, added to a copy of a
model file (:class:`FitCodesRequest` -> :class:`~relattr_viz.codes.CodeFits`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.attributes.settings import DEFAULT_TRAIN_PER_CATEGORY
from relattr_viz.limits import number_list
from relattr_viz.progress import StageProgress

if TYPE_CHECKING:  # imported where used: the CLI imports this module without torch
    from relattr_viz.codes import CodeFits

__all__ = ["MAX_CODE_BYTES", "FitCodesRequest", "code_sizes", "run_fit_codes"]

#: the largest code size a fit may ask for, in bytes
MAX_CODE_BYTES = 64


@dataclass(frozen=True)
class FitCodesRequest:
    """What ``relattr-viz fit-codes`` asks for (each field is the flag of its name)."""

    model: Path
    osr: Path
    out: Path
    #: code sizes in bytes, comma-separated as the flag takes them (None: BRS's and RRS's for the
    #: model's M and N = 8)
    bytes: str | None = None
    seed: int | None = None  # None: the model's training seed
    train_per_category: int = DEFAULT_TRAIN_PER_CATEGORY
    force: bool = False


def code_sizes(text: str | None) -> tuple[int, ...]:
    """The byte counts of ``text`` (comma-separated, each in 1..:data:`MAX_CODE_BYTES` and once;
    None: none given), read as every command reads a number list (:func:`~relattr_viz.limits.number_list`)."""
    if text is None:
        return ()
    return number_list(text, "bytes", 1, MAX_CODE_BYTES, what="byte counts")


def run_fit_codes(request: FitCodesRequest, progress: StageProgress | None = None) -> CodeFits:
    """Check the sizes (before torch is imported), then fit the codes and write the new model file
    and its card (:func:`~relattr_viz.attributes.code_fit.add_code_fits`); returns the fits."""
    sizes = code_sizes(request.bytes)
    from relattr_viz.attributes.code_fit import add_code_fits

    return add_code_fits(
        request.model,
        request.osr,
        request.out,
        sizes=sizes or None,
        seed=request.seed,
        train_per_category=request.train_per_category,
        progress=progress,
        force=request.force,
    )
