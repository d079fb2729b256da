"""Equal-bytes codes fit on the OSR training images, stored in a model file (``relattr-viz fit-codes``).

:func:`default_code_sizes` names the codes a model carries: ``pca-sign``, ``itq`` and ``pq`` at
BRS's and RRS's sizes for its M attributes and the protocol's default N (3 and 27 bytes for
M = 6, N = 8). :func:`osr_code_fits` fits them on features of OSR training images (no labels,
no photometric copies). :func:`add_code_fits` writes a copy of a model file with them (every
other tensor byte-identical) and its card; :func:`relattr_viz.attributes.train.train_attributes`
fits them at training time on the same training images as the rankers.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from numpy.typing import NDArray

from relattr_viz.atomic import atomic_write, check_distinct, check_output_path
from relattr_viz.attributes.card import card_path
from relattr_viz.attributes.model_file import read_model_file, save_model
from relattr_viz.attributes.settings import DEFAULT_TRAIN_PER_CATEGORY
from relattr_viz.attributes.training_set import training_images
from relattr_viz.codes import CodeFits, Scheme, code_tensors, fit_code_set
from relattr_viz.descriptors import bytes_per_code
from relattr_viz.errors import ConfigError
from relattr_viz.progress import StageProgress

if TYPE_CHECKING:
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
    model_path: Path, osr_dir: Path, seed: int, per_cat: int, progress: StageProgress | None
) -> tuple[NDArray[np.float32], str]:
    from relattr_viz.attributes.model import load_model
    from relattr_viz.features import extract_batches
    from relattr_viz.progress import for_stage

    model = load_model(model_path, device="cpu")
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
    """
    t0 = time.perf_counter()
    out = check_output_path(Path(out), force=force)
    card_out = check_output_path(card_path(out), force=force)
    check_distinct([("model file", out), ("model card", card_out)], [("model file", Path(model_path))])
    file = read_model_file(Path(model_path))
    m = len(json.loads(file.metadata["attribute_names"]))
    use_seed = int(file.metadata.get("seed", "0")) if seed is None else seed
    wanted = tuple(sizes) if sizes else default_code_sizes(m)
    feats, source = _training_features(
        Path(model_path), Path(osr_dir), use_seed, train_per_category, progress
    )
    fits = osr_code_fits(feats, wanted, use_seed, source)
    tensors, meta_codes = code_fit_tensors(fits)
    kept = {n: t for n, t in file.tensors.items() if not n.startswith("codes.")}
    meta = {k: v for k, v in file.metadata.items() if k not in ("format", "format_version", "tensors_sha256")}
    meta["codes"] = meta_codes
    sha = save_model(out, {**kept, **tensors}, meta, force=force)
    _write_card(Path(model_path), out, card_out, sha, fits, time.perf_counter() - t0, force)
    return fits


def _write_card(
    model_path: Path, out: Path, card_out: Path, sha: str, fits: CodeFits, seconds: float, force: bool
) -> None:
    src = card_path(model_path)
    card: dict[str, Any] = json.loads(src.read_text()) if src.is_file() else {}
    card["model_file"] = out.name
    card["sha256"] = sha
    card["codes"] = {**fits.describe(), "fit_seconds": round(seconds, 1)}
    with atomic_write(card_out, force=force) as fh:
        fh.write((json.dumps(card, indent=2) + "\n").encode())
