"""The attribute-model file format (one safetensors file, never pickle): writing it, and reading
it back with its format and tensor digest checked (:func:`read_model_file`); the parts that
:class:`~relattr_viz.attributes.model.AttributeModel` runs are built from it by
:mod:`relattr_viz.attributes.model_parts`.

File layout (``.safetensors``; every value of the metadata is a string):

Tensors
    ``norm.mean``, ``norm.std`` (D,) float32: training-set feature statistics;
    ``linear.fc.weight`` (M, D), ``linear.fc.bias`` (M,): the per-image RankNet ranker; with
    ``linear_hidden`` = H > 0 also ``linear.hidden_fc.weight`` (H, D), ``linear.hidden_fc.bias``
    (H,), and then ``linear.fc.weight`` is (M, H);
    ``absolute.fc.weight`` (K, D), ``absolute.fc.bias`` (K,): the scene-category classifier;
    ``context.*``: the :class:`~relattr_viz.attributes.rankers.ContextRanker` (only if present);
    ``backbone.*``: fine-tuned backbone weights (only if the backbone was fine-tuned);
    ``codes.*``: equal-bytes codes of the feature fit on the OSR training images (optional; the
    layout is :mod:`relattr_viz.codes._store`'s), described by the metadata ``codes``.
    Heads are stored as float16 (accuracy in the model card is measured on the stored weights).
Metadata
    ``format`` = ``relattr-viz-attribute-model``, ``format_version`` = ``1``, ``feature_name``,
    ``feature_dim``, ``feature_fingerprint``, ``attribute_names`` and ``scene_categories`` (JSON
    lists), ``rankers`` (JSON list, ``linear`` and optionally ``context``), ``linear_hidden``
    (optional, default 0), ``context_config`` (JSON object; ``base_hidden`` optional, default 0:
    the context ranker's per-image part), ``backbone`` (``pretrained`` or ``fine-tuned``),
    ``tensors_sha256`` (sha256 over every tensor's name, dtype, shape and bytes, in name order:
    catches edited tensor bytes, which safetensors itself does not; it covers ``codes.*`` too),
    ``codes`` (optional JSON: what the code fits were fit on, and which codes they hold).

A model's identity is the sha256 of its file bytes (``AttributeModel.sha256``).
"""

from __future__ import annotations

import hashlib
import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from relattr_viz.atomic import atomic_write
from relattr_viz.errors import ModelError, printable
from relattr_viz.infiles import read_limited
from relattr_viz.limits import MAX_MODEL_BYTES

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "ModelFile",
    "model_bytes",
    "read_model_file",
    "save_model",
    "tensors_digest",
]

FORMAT = "relattr-viz-attribute-model"
FORMAT_VERSION = "1"
_REQUIRED_META = (
    "format",
    "format_version",
    "feature_name",
    "feature_dim",
    "feature_fingerprint",
    "attribute_names",
    "scene_categories",
    "rankers",
    "context_config",
    "backbone",
    "tensors_sha256",
)
_MAX_HEADER = 100 * 1024 * 1024


def tensors_digest(tensors: Mapping[str, torch.Tensor]) -> str:
    """sha256 over every tensor's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(name.encode())
        h.update(str(t.dtype).encode())
        h.update(repr(tuple(t.shape)).encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def model_bytes(tensors: Mapping[str, torch.Tensor], metadata: Mapping[str, str]) -> bytes:
    """The bytes of a model file of ``tensors`` and ``metadata`` (format and digest added)."""
    from safetensors.torch import save

    tensors = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    meta = {str(k): printable(str(v)) for k, v in metadata.items()}  # e.g. a folder name not in UTF-8
    meta["format"] = FORMAT
    meta["format_version"] = FORMAT_VERSION
    meta["tensors_sha256"] = tensors_digest(tensors)
    return bytes(save(tensors, metadata=meta))


def save_model(
    path: Path,
    tensors: Mapping[str, torch.Tensor],
    metadata: Mapping[str, str],
    force: bool = False,
) -> str:
    """Write a model file atomically; returns the sha256 of its bytes."""
    data = model_bytes(tensors, metadata)
    with atomic_write(Path(path), force=force) as fh:
        fh.write(data)
    return hashlib.sha256(data).hexdigest()


def _read_header(data: bytes, path: Path) -> dict[str, Any]:
    if len(data) < 8:
        raise ModelError("not a safetensors file (shorter than its 8-byte header length)", path)
    (n,) = struct.unpack("<Q", data[:8])
    if n > _MAX_HEADER or 8 + n > len(data):
        raise ModelError("truncated or not a safetensors file (header length exceeds the file)", path)
    try:
        header = json.loads(data[8 : 8 + n].decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        raise ModelError(f"corrupt safetensors header: {exc}", path) from exc
    if not isinstance(header, dict):
        raise ModelError("corrupt safetensors header (not a JSON object)", path)
    return header


@dataclass(frozen=True)
class ModelFile:
    """A model file read and checked as a relattr-viz model of this format (not yet its parts)."""

    path: Path
    sha256: str  # of the file's bytes: the model's identity
    metadata: dict[str, str]
    tensors: dict[str, torch.Tensor]


def read_model_file(path: Path) -> ModelFile:
    """Read ``path``: a safetensors file with this format's metadata and intact tensors."""
    from safetensors import SafetensorError
    from safetensors.torch import load

    # a regular file within a size limit, opened without blocking: never a FIFO, /dev/zero, a
    # sparse file of gigabytes read whole
    data = read_limited(path, ModelError, "model file", MAX_MODEL_BYTES)
    header = _read_header(data, path)
    raw_meta = header.get("__metadata__")
    if not isinstance(raw_meta, dict):
        raise ModelError("no metadata in the safetensors header; not a relattr-viz model", path)
    meta = {str(k): str(v) for k, v in raw_meta.items()}
    missing = [k for k in _REQUIRED_META if k not in meta]
    if missing:
        raise ModelError(f"metadata lacks {missing}", path)
    if meta["format"] != FORMAT:
        raise ModelError(f"format is {meta['format']!r}, expected {FORMAT!r}", path)
    if meta["format_version"] != FORMAT_VERSION:
        raise ModelError(
            f"format_version {meta['format_version']!r} is not supported (expected {FORMAT_VERSION})", path
        )
    try:
        tensors = load(data)
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise ModelError(f"corrupt or truncated safetensors data: {exc}", path) from exc
    if tensors_digest(tensors) != meta["tensors_sha256"]:
        raise ModelError("tensor data does not match its recorded sha256 (tampered or corrupt)", path)
    return ModelFile(path, hashlib.sha256(data).hexdigest(), meta, dict(tensors))
