"""Equal-bytes codes fit on the OSR training images, stored in a model file (``relattr-viz fit-codes``).

:func:`default_code_sizes` names the codes a model carries: ``pca-sign``, ``itq`` and ``pq`` at
BRS's and RRS's sizes for its M attributes and the protocol's default N (3 and 27 bytes for
M = 6, N = 8). :func:`osr_code_fits` fits them on features of OSR training images (no labels,
no photometric copies). :func:`add_code_fits` writes a copy of a model file with them (every
other tensor byte-identical) and its card; :func:`relattr_viz.attributes.train.train_attributes`
fits them at training time on the same training images as the rankers.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from numpy.typing import NDArray

from relattr_viz.atomic import atomic_write, check_distinct, check_output_path, folders_undone_on_failure
from relattr_viz.attributes.card import card_path
from relattr_viz.attributes.model_file import model_bytes, read_model_file
from relattr_viz.attributes.settings import DEFAULT_TRAIN_PER_CATEGORY
from relattr_viz.attributes.training_set import training_images
from relattr_viz.codes import CodeFits, Scheme, code_tensors, fit_code_set
from relattr_viz.descriptors import bytes_per_code
from relattr_viz.errors import ConfigError, ModelError
from relattr_viz.infiles import read_json
from relattr_viz.limits import MAX_CARD_BYTES
from relattr_viz.progress import StageProgress

if TYPE_CHECKING:
    from relattr_viz.attributes.model import AttributeModel
    from relattr_viz.features import FeatureExtractor

__all__ = ["DEFAULT_PROTOTYPES", "add_code_fits", "code_fit_tensors", "default_code_sizes", "osr_code_fits"]

#: the N the stored codes are sized for by default (the protocol's default prototypes)
DEFAULT_PROTOTYPES = 8
STORED_SCHEMES = (Scheme.PCA_SIGN, Scheme.ITQ, Scheme.PQ)
FIT_ON = "OSR training images"


def default_code_sizes(attributes: int, prototypes: int = DEFAULT_PROTOTYPES) -> tuple[int, ...]:
    """BRS's and RRS's bytes for M = ``attributes`` and N = ``prototypes``."""
    return tuple(dict.fromkeys((bytes_per_code(attributes), bytes_per_code(attributes * (prototypes + 1)))))


def osr_code_fits(
    train_features: NDArray[np.floating[Any]], sizes: Sequence[int], seed: int, source: str
) -> CodeFits:
    """Every stored scheme at every size of ``sizes``, fit on OSR training features."""
    if not sizes:
        raise ConfigError("no code sizes to fit", option="bytes")
    wanted = [(s, int(b)) for b in sizes for s in STORED_SCHEMES]
    return fit_code_set(np.asarray(train_features, dtype=np.float32), wanted, seed, FIT_ON, source)


def code_fit_tensors(fits: CodeFits) -> tuple[dict[str, torch.Tensor], str]:
    """The model file's ``codes.*`` tensors and its ``codes`` metadata."""
    arrays, meta = code_tensors(fits)
    return {n: torch.from_numpy(np.ascontiguousarray(a)) for n, a in arrays.items()}, meta


def _training_features(
    model: AttributeModel, osr_dir: Path, seed: int, per_cat: int, progress: StageProgress | None
) -> tuple[NDArray[np.float32], str]:
    from relattr_viz.features import extract_batches
    from relattr_viz.progress import for_stage

    arrays, split = training_images(osr_dir, seed, per_cat, progress)
    ext: FeatureExtractor = model.extractor
    feats = extract_batches(ext, arrays, 64, for_stage(progress, "features"))
    return feats, f"{len(arrays)} training images of {Path(osr_dir).resolve().name} ({split}; seed {seed})"


def add_code_fits(
    model_path: Path,
    osr_dir: Path,
    out: Path,
    sizes: Sequence[int] | None = None,
    seed: int | None = None,
    train_per_category: int = DEFAULT_TRAIN_PER_CATEGORY,
    progress: StageProgress | None = None,
    force: bool = False,
) -> CodeFits:
    """Write ``out``: ``model_path`` with codes fit on the OSR training images (replacing any it
    had), every other tensor and metadata entry unchanged; and ``<out stem>.card.json``, a copy of
    the model's card (when it has one) with the new sha256 and a ``codes`` section.

    ``seed`` (default: the model's training seed) picks the training split as training did and
    seeds the fits; ``sizes`` default to :func:`default_code_sizes` for the model's M.

    Everything is read and checked before any work (the model file once, every part and metadata
    field of it; the card beside it), and the two outputs are written together: a failure leaves
    neither (:func:`_write_outputs`).
    """
    from relattr_viz.attributes.model import model_from_file

    t0 = time.perf_counter()
    with folders_undone_on_failure(Path(out).parent):  # a failed run leaves no folder it made
        out = check_output_path(Path(out), force=force)
        card_out = check_output_path(card_path(out), force=force)
        check_distinct([("model file", out), ("model card", card_out)], [("model file", Path(model_path))])
        file = read_model_file(Path(model_path))
        model = model_from_file(file, device="cpu")
        card = _source_card(Path(model_path))
        use_seed = (model.training_seed or 0) if seed is None else seed
        wanted = tuple(sizes) if sizes else default_code_sizes(len(model.attribute_names))
        feats, source = _training_features(model, Path(osr_dir), use_seed, train_per_category, progress)
        fits = osr_code_fits(feats, wanted, use_seed, source)
        tensors, meta_codes = code_fit_tensors(fits)
        kept = {n: t for n, t in file.tensors.items() if not n.startswith("codes.")}
        meta = {
            k: v for k, v in file.metadata.items() if k not in ("format", "format_version", "tensors_sha256")
        }
        meta["codes"] = meta_codes
        data = model_bytes({**kept, **tensors}, meta)
        card["model_file"] = out.name
        card["sha256"] = hashlib.sha256(data).hexdigest()
        card["codes"] = {**fits.describe(), "fit_seconds": round(time.perf_counter() - t0, 1)}
        _write_outputs((out, data), (card_out, (json.dumps(card, indent=2) + "\n").encode()), force)
    return fits


def _source_card(model_path: Path) -> dict[str, Any]:
    """The card beside the input model (empty when it has none), read and checked before any work:
    a regular file of JSON, holding an object."""
    src = card_path(model_path)
    if not (src.exists() or src.is_symlink()):
        return {}
    card = read_json(src, ModelError, "model card", MAX_CARD_BYTES)
    if not isinstance(card, dict):
        raise ModelError(f"the model card holds a JSON {type(card).__name__}, not an object", src)
    return card


def _write_outputs(model: tuple[Path, bytes], card: tuple[Path, bytes], force: bool) -> None:
    """The model file and its card, both or neither: the model is written and synced to its
    temporary sibling, then the card is written and put in place, then the model; a card put in
    place before the model failed is removed again."""
    (out, data), (card_out, card_data) = model, card
    card_placed = False
    try:
        with atomic_write(out, force=force) as fm:
            fm.write(data)
            fm.flush()
            os.fsync(fm.fileno())  # a full disk shows here, before the card is in place
            with atomic_write(card_out, force=force) as fc:
                fc.write(card_data)
            card_placed = True
    except BaseException:
        if card_placed:
            with contextlib.suppress(OSError):
                card_out.unlink()
        raise
