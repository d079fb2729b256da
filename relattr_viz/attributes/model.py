"""The attribute-model bundle and its file format (one safetensors file, never pickle).

File layout (``.safetensors``; every value of the metadata is a string):

Tensors
    ``norm.mean``, ``norm.std`` (D,) float32: training-set feature statistics;
    ``linear.fc.weight`` (M, D), ``linear.fc.bias`` (M,): the per-image RankNet ranker; with
    ``linear_hidden`` = H > 0 also ``linear.hidden_fc.weight`` (H, D), ``linear.hidden_fc.bias``
    (H,), and then ``linear.fc.weight`` is (M, H);
    ``absolute.fc.weight`` (K, D), ``absolute.fc.bias`` (K,): the scene-category classifier;
    ``context.*``: the :class:`~relattr_viz.attributes.rankers.ContextRanker` (only if present);
    ``backbone.*``: fine-tuned backbone weights (only if the backbone was fine-tuned).
    Heads are stored as float16 (accuracy in the model card is measured on the stored weights).
Metadata
    ``format`` = ``relattr-viz-attribute-model``, ``format_version`` = ``1``, ``feature_name``,
    ``feature_dim``, ``feature_fingerprint``, ``attribute_names`` and ``scene_categories`` (JSON
    lists), ``rankers`` (JSON list, ``linear`` and optionally ``context``), ``linear_hidden``
    (optional, default 0), ``context_config`` (JSON object; ``base_hidden`` optional, default 0:
    the context ranker's per-image part), ``backbone`` (``pretrained`` or ``fine-tuned``),
    ``tensors_sha256`` (sha256 over every tensor's name, dtype, shape and bytes, in name order:
    catches edited tensor bytes, which safetensors itself does not).

A model's identity is the sha256 of its file bytes (:attr:`AttributeModel.sha256`).
"""

from __future__ import annotations

import hashlib
import json
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from relattr_viz.atomic import atomic_write
from relattr_viz.attributes.rankers import AbsoluteHead, ContextRanker, FeatureNorm, LinearRanker
from relattr_viz.batching import batch_slices
from relattr_viz.errors import ModelError
from relattr_viz.features import FEATURE_DIMS, FeatureExtractor, get_extractor
from relattr_viz.features.efficientnet import EfficientNetLite0Extractor
from relattr_viz.limits import printable

__all__ = [
    "DEFAULT_MODEL",
    "FORMAT",
    "FORMAT_VERSION",
    "AttributeModel",
    "FrameDescriptors",
    "default_model_path",
    "load_model",
    "save_model",
    "shipped_models",
    "tensors_digest",
]

FORMAT = "relattr-viz-attribute-model"
FORMAT_VERSION = "1"
#: File name (in ``relattr_viz/models/``) of the shipped default model.
DEFAULT_MODEL = "efficientnet-lite0-bands.safetensors"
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
# Bounds on the sizes a header may give, checked (with the tensors' shapes) before any module is
# built, so that a crafted header cannot make loading allocate without bound.
_MAX_ATTRIBUTES = 64
_MAX_CATEGORIES = 1024
_MAX_UNITS = 65_536  # hidden units of a head or of the context ranker
_MAX_LAYERS = 64
_MAX_HEADS = 1024


@dataclass(frozen=True)
class FrameDescriptors:
    """Per-frame outputs of :meth:`AttributeModel.describe`, batched over B frames."""

    scores: NDArray[np.float32]  # (B, M) per-image ranker scores
    absolute: NDArray[np.float32]  # (B, K) scene-category probabilities
    features: NDArray[np.float16]  # (B, D) raw features, what the context ranker needs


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


def save_model(
    path: Path,
    tensors: Mapping[str, torch.Tensor],
    metadata: Mapping[str, str],
    force: bool = False,
) -> str:
    """Write a model file atomically; returns the sha256 of its bytes."""
    from safetensors.torch import save

    tensors = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    meta = {str(k): printable(str(v)) for k, v in metadata.items()}  # e.g. a folder name not in UTF-8
    meta["format"] = FORMAT
    meta["format_version"] = FORMAT_VERSION
    meta["tensors_sha256"] = tensors_digest(tensors)
    data = save(tensors, metadata=meta)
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


def _json_list(meta: Mapping[str, str], key: str, path: Path, most: int = _MAX_CATEGORIES) -> tuple[str, ...]:
    try:
        value = json.loads(meta[key])
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ModelError(f"metadata {key!r} is not JSON: {exc}", path) from exc
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or not value:
        raise ModelError(f"metadata {key!r} must be a non-empty JSON list of strings", path)
    if len(value) > most:
        raise ModelError(f"metadata {key!r} lists {len(value)} names, more than the {most} allowed", path)
    return tuple(value)


def _bounded_int(value: object, key: str, low: int, high: int, path: Path) -> int:
    """An integer header value in ``low..high``; ModelError naming the key otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ModelError(f"metadata {key!r} must be an integer, got {value!r}"[:200], path)
    try:
        number = int(value)
    except ValueError:
        raise ModelError(f"metadata {key!r} is not an integer: {str(value)[:40]!r}", path) from None
    if not low <= number <= high:
        raise ModelError(f"metadata {key!r} = {number} is outside {low}..{high}", path)
    return number


def _context_settings(meta: Mapping[str, str], path: Path) -> dict[str, int]:
    """The context ranker's sizes from ``context_config``, each within its bound."""
    try:
        cfg = json.loads(meta["context_config"])
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ModelError(f"metadata 'context_config' is invalid: {exc}", path) from exc
    if not isinstance(cfg, dict):
        raise ModelError("metadata 'context_config' must be a JSON object", path)
    try:
        out = {
            "hidden": _bounded_int(cfg["hidden"], "context_config.hidden", 1, _MAX_UNITS, path),
            "layers": _bounded_int(cfg["layers"], "context_config.layers", 1, _MAX_LAYERS, path),
            "heads": _bounded_int(cfg["heads"], "context_config.heads", 1, _MAX_HEADS, path),
            "base_hidden": _bounded_int(
                cfg.get("base_hidden", 0), "context_config.base_hidden", 0, _MAX_UNITS, path
            ),
        }
    except KeyError as exc:
        raise ModelError(f"metadata 'context_config' lacks {exc}", path) from None
    if out["hidden"] % out["heads"]:
        raise ModelError(
            f"metadata 'context_config': hidden {out['hidden']} is not a multiple of heads {out['heads']}",
            path,
        )
    return out


def _check_context_shapes(
    ctx: Mapping[str, torch.Tensor], d: int, m: int, cfg: Mapping[str, int], path: Path
) -> None:
    """The context.* tensors must be exactly those of a ContextRanker of ``cfg`` (checked on the
    meta device: no memory is allocated for the sizes the header claims)."""
    try:
        with torch.device("meta"):
            probe = ContextRanker(d, m, **cfg)
    except (AssertionError, ValueError, RuntimeError) as exc:
        raise ModelError(f"metadata 'context_config' is invalid: {exc}", path) from exc
    want = {n: tuple(t.shape) for n, t in probe.state_dict().items()}
    got = {n: tuple(t.shape) for n, t in ctx.items()}
    if want != got:
        missing = sorted(set(want) - set(got))[:3]
        extra = sorted(set(got) - set(want))[:3]
        wrong = sorted(n for n in set(want) & set(got) if want[n] != got[n])[:3]
        raise ModelError(
            "context ranker tensors do not fit its context_config "
            f"(missing {missing}, unexpected {extra}, wrong shape {wrong})",
            path,
        )


def _expect(
    tensors: Mapping[str, torch.Tensor], name: str, shape: tuple[int, ...], path: Path
) -> torch.Tensor:
    if name not in tensors:
        raise ModelError(f"missing tensor {name!r}", path)
    t = tensors[name]
    if tuple(t.shape) != shape:
        raise ModelError(f"tensor {name!r} has shape {tuple(t.shape)}, expected {shape}", path)
    if not torch.isfinite(t.float()).all():
        raise ModelError(f"tensor {name!r} holds non-finite values", path)
    return t.float()


class AttributeModel:
    """A loaded, validated attribute model: feature extractor + heads (see the module docstring)."""

    def __init__(  # noqa: C901, PLR0912, PLR0915 - issue 12: file parsing still to move out
        self,
        path: Path,
        sha256: str,
        metadata: Mapping[str, str],
        tensors: Mapping[str, torch.Tensor],
        device: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.sha256 = sha256
        self.name = self.path.stem
        self.metadata = dict(metadata)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        p = self.path
        self.feature_name = self.metadata["feature_name"]
        if self.feature_name not in FEATURE_DIMS:
            raise ModelError(
                f"unknown feature extractor {self.feature_name!r}; expected one of {sorted(FEATURE_DIMS)}", p
            )
        try:
            self.feature_dim = int(self.metadata["feature_dim"])
        except ValueError:
            raise ModelError("metadata 'feature_dim' is not an integer", p) from None
        if self.feature_dim != FEATURE_DIMS[self.feature_name]:
            raise ModelError(
                f"feature_dim {self.feature_dim} does not match {self.feature_name} "
                f"({FEATURE_DIMS[self.feature_name]})",
                p,
            )
        self.attribute_names = _json_list(self.metadata, "attribute_names", p, _MAX_ATTRIBUTES)
        self.scene_categories = _json_list(self.metadata, "scene_categories", p)
        rankers = _json_list(self.metadata, "rankers", p)
        if "linear" not in rankers or not set(rankers) <= {"linear", "context"}:
            raise ModelError(
                f"metadata 'rankers' must hold 'linear' and optionally 'context', got {rankers}", p
            )
        self.rankers = rankers
        self.has_context = "context" in rankers
        d, m, k = self.feature_dim, len(self.attribute_names), len(self.scene_categories)

        hidden = _bounded_int(self.metadata.get("linear_hidden", "0"), "linear_hidden", 0, _MAX_UNITS, p)
        # Every shape is checked against the header before a module is built (nothing is
        # allocated for sizes that only the header claims).
        mean = _expect(tensors, "norm.mean", (d,), p)
        std = _expect(tensors, "norm.std", (d,), p)
        if not bool((std > 0).all()):
            raise ModelError("tensor 'norm.std' must be positive", p)
        head = {"linear.fc.weight": (m, hidden or d), "linear.fc.bias": (m,)}
        if hidden:
            head |= {"linear.hidden_fc.weight": (hidden, d), "linear.hidden_fc.bias": (hidden,)}
        head |= {"absolute.fc.weight": (k, d), "absolute.fc.bias": (k,)}
        checked = {name: _expect(tensors, name, shape, p) for name, shape in head.items()}
        ctx = {n[len("context.") :]: t.float() for n, t in tensors.items() if n.startswith("context.")}
        ctx_cfg = _context_settings(self.metadata, p) if self.has_context else None
        if ctx_cfg is not None:
            _check_context_shapes(ctx, d, m, ctx_cfg, p)

        self._norm = FeatureNorm(d)
        self._norm.mean.data, self._norm.std.data = mean, std
        self._linear = LinearRanker(d, m, hidden)
        if self._linear.hidden_fc is not None:
            self._linear.hidden_fc.weight.data = checked["linear.hidden_fc.weight"]
            self._linear.hidden_fc.bias.data = checked["linear.hidden_fc.bias"]
        self._linear.fc.weight.data = checked["linear.fc.weight"]
        self._linear.fc.bias.data = checked["linear.fc.bias"]
        self._absolute = AbsoluteHead(d, k)
        self._absolute.fc.weight.data = checked["absolute.fc.weight"]
        self._absolute.fc.bias.data = checked["absolute.fc.bias"]
        self._context: ContextRanker | None = None
        if ctx_cfg is not None:
            self._context = ContextRanker(d, m, **ctx_cfg)
            try:
                self._context.load_state_dict(ctx, strict=True)
            except RuntimeError as exc:
                first = str(exc).strip().splitlines()
                raise ModelError(f"context ranker tensors do not fit: {' '.join(first[:3])}", p) from exc
            for n, t in ctx.items():
                if not torch.isfinite(t).all():
                    raise ModelError(f"tensor 'context.{n}' holds non-finite values", p)
        elif ctx:
            raise ModelError("file holds context.* tensors but 'rankers' does not list 'context'", p)
        for module in (self._norm, self._linear, self._absolute, self._context):
            if module is not None:
                module.eval().to(self.device)
        self.backbone = self.metadata["backbone"]
        self._backbone_sd = {
            n[len("backbone.") :]: t for n, t in tensors.items() if n.startswith("backbone.")
        }
        if self.backbone not in ("pretrained", "fine-tuned"):
            raise ModelError(
                f"metadata 'backbone' must be 'pretrained' or 'fine-tuned', got {self.backbone!r}", p
            )
        if (self.backbone == "fine-tuned") != bool(self._backbone_sd):
            raise ModelError("metadata 'backbone' disagrees with the backbone.* tensors present", p)
        if self._backbone_sd and self.feature_name != "efficientnet-lite0":
            raise ModelError("only efficientnet-lite0 backbones can be fine-tuned", p)
        self._extractor: FeatureExtractor | None = None

    @property
    def extractor(self) -> FeatureExtractor:
        """The feature extractor (built on first use, its fingerprint checked against the file)."""
        if self._extractor is None:
            dev = str(self.device)
            ext: FeatureExtractor
            if self._backbone_sd:
                ext = EfficientNetLite0Extractor(device=dev, state_dict=self._backbone_sd)
            else:
                ext = get_extractor(self.feature_name, device=dev)
            if ext.fingerprint != self.metadata["feature_fingerprint"]:
                raise ModelError(
                    f"the installed {self.feature_name} weights ({ext.fingerprint[:40]}) differ from "
                    f"those the model was trained with ({self.metadata['feature_fingerprint'][:40]})",
                    self.path,
                )
            self._extractor = ext
        return self._extractor

    def heads_from_features(
        self, features: NDArray[np.floating[Any]]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """``(B, D)`` raw features -> (per-image scores ``(B, M)``, scene probabilities ``(B, K)``)."""
        x = self._features_tensor(features)
        with torch.inference_mode():
            z = self._norm(x)
            scores = self._linear(z)
            probs = torch.softmax(self._absolute(z), dim=-1)
        return (
            np.asarray(scores.cpu().numpy(), dtype=np.float32),
            np.asarray(probs.cpu().numpy(), dtype=np.float32),
        )

    def _features_tensor(self, features: NDArray[np.floating[Any]], what: str = "features") -> torch.Tensor:
        arr = np.asarray(features)
        if arr.ndim != 2 or arr.shape[1] != self.feature_dim:
            raise ModelError(f"{what} must have shape (n, {self.feature_dim}), got {arr.shape}", self.path)
        return torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32)).to(self.device)

    def describe(self, gray_images: Sequence[NDArray[np.generic]], batch_size: int = 32) -> FrameDescriptors:
        """Features, per-image scores and scene probabilities of B gray images (any size)."""
        n = len(gray_images)
        m, k = len(self.attribute_names), len(self.scene_categories)
        scores = np.zeros((n, m), dtype=np.float32)
        absolute = np.zeros((n, k), dtype=np.float32)
        feats = np.zeros((n, self.feature_dim), dtype=np.float16)
        ext = self.extractor
        for part in batch_slices(n, batch_size):
            f = ext.extract(gray_images[part])
            s, a = self.heads_from_features(f)
            scores[part], absolute[part], feats[part] = s, a, f.astype(np.float16)
        return FrameDescriptors(scores=scores, absolute=absolute, features=feats)

    def context_scores(self, sets: NDArray[np.floating[Any]], chunk: int = 4096) -> NDArray[np.float32]:
        """``(S, L, D)`` raw features of S sets -> ``(S, L, M)`` set-conditioned scores."""
        if self._context is None:
            raise ModelError("this model has no context ranker", self.path)
        arr = np.asarray(sets, dtype=np.float32)
        if arr.ndim != 3 or arr.shape[2] != self.feature_dim:
            raise ModelError(f"sets must have shape (S, L, {self.feature_dim}), got {arr.shape}", self.path)
        out = np.zeros((arr.shape[0], arr.shape[1], len(self.attribute_names)), dtype=np.float32)
        for part in batch_slices(arr.shape[0], chunk):
            x = torch.from_numpy(np.ascontiguousarray(arr[part])).to(self.device)
            with torch.inference_mode():
                out[part] = self._context(self._norm(x)).cpu().numpy()
        return out

    def context_strengths(
        self, query_features: NDArray[np.floating[Any]], prototype_features: NDArray[np.floating[Any]]
    ) -> NDArray[np.float32]:
        """Strength of each prototype w.r.t. each query, scored on the set {q, p_1..p_N}.

        ``(Q, D)`` and ``(N, D)`` -> ``(Q, M, N + 1)`` float32; column 0 is 0 (the query itself),
        column i is ``s_j(p_i | set) - s_j(q | set)``. Vectorised over the Q queries.
        """
        q = self._features_tensor(query_features, "query_features").cpu().numpy()
        p = self._features_tensor(prototype_features, "prototype_features").cpu().numpy()
        sets = np.concatenate([q[:, None, :], np.broadcast_to(p[None], (len(q), *p.shape))], axis=1)
        s = self.context_scores(sets)
        strengths = s - s[:, :1, :]
        strengths[:, 0, :] = 0.0
        return np.ascontiguousarray(strengths.transpose(0, 2, 1))


def load_model(path: Path | None = None, device: str | None = None) -> AttributeModel:
    """Load and validate a model file (``None``: the shipped default). Problems -> :class:`ModelError`."""
    from safetensors import SafetensorError
    from safetensors.torch import load

    path = default_model_path() if path is None else Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"cannot read the model file: {exc.strerror or exc}", path) from exc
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
    return AttributeModel(path, hashlib.sha256(data).hexdigest(), meta, tensors, device=device)


def _models_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "models"


def shipped_models() -> dict[str, Path]:
    """The model files shipped in ``relattr_viz/models/``: name (file stem) -> path."""
    folder = _models_dir()
    if not folder.is_dir():
        return {}
    return {p.stem: p for p in sorted(folder.glob("*.safetensors"))}


def default_model_path() -> Path:
    """Path of the shipped default model (:data:`DEFAULT_MODEL`)."""
    path = _models_dir() / DEFAULT_MODEL
    if not path.is_file():
        raise ModelError("the shipped default model is missing (reinstall relattr-viz)", path)
    return path
