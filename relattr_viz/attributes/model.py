"""The attribute-model bundle: a loaded, checked model file (its format is in
:mod:`relattr_viz.attributes.model_file`, its parsing in :mod:`relattr_viz.attributes.model_parts`)
that turns gray images into per-image scores, scene probabilities and features, and sets of
features into context scores.

A model's identity is the sha256 of its file bytes (:attr:`AttributeModel.sha256`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from relattr_viz.attributes.model_file import ModelFile, read_model_file
from relattr_viz.attributes.model_parts import ModelParts, parse_model
from relattr_viz.batching import batch_slices
from relattr_viz.errors import ModelError
from relattr_viz.features import FeatureExtractor, get_extractor
from relattr_viz.features.efficientnet import EfficientNetLite0Extractor

__all__ = [
    "DEFAULT_MODEL",
    "AttributeModel",
    "FrameDescriptors",
    "default_model_path",
    "load_model",
    "model_from_file",
    "shipped_models",
]

#: File name (in ``relattr_viz/models/``) of the shipped default model.
DEFAULT_MODEL = "efficientnet-lite0-bands.safetensors"


@dataclass(frozen=True)
class FrameDescriptors:
    """Per-frame outputs of :meth:`AttributeModel.describe`, batched over B frames."""

    scores: NDArray[np.float32]  # (B, M) per-image ranker scores
    absolute: NDArray[np.float32]  # (B, K) scene-category probabilities
    features: NDArray[np.float16]  # (B, D) raw features, what the context ranker needs


class AttributeModel:
    """A loaded, validated attribute model: feature extractor + heads (see
    :mod:`~relattr_viz.attributes.model_file` for the file)."""

    def __init__(
        self,
        path: Path,
        sha256: str,
        metadata: Mapping[str, str],
        parts: ModelParts,
        device: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.sha256 = sha256
        self.name = self.path.stem
        self.metadata = dict(metadata)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.feature_name = parts.feature_name
        self.feature_dim = parts.feature_dim
        self.attribute_names = parts.attribute_names
        self.scene_categories = parts.scene_categories
        self.rankers = parts.rankers
        self.has_context = parts.context is not None
        self.backbone = parts.backbone
        self._norm = parts.norm
        self._linear = parts.linear
        self._absolute = parts.absolute
        self._context = parts.context
        for module in (self._norm, self._linear, self._absolute, self._context):
            if module is not None:
                module.eval().to(self.device)
        self._backbone_sd = parts.backbone_state
        #: the equal-bytes codes fit on the OSR training images (``fits`` empty: none in the file)
        self.code_fits = parts.code_fits
        #: the seed training used, as the file says (None: it does not)
        self.training_seed = parts.seed
        #: bytes of each part (tensor name prefix: norm, linear, ...) as the file stores it
        self.stored_bytes: dict[str, int] = {}
        self._extractor: FeatureExtractor | None = None

    def part_bytes(self) -> dict[str, int]:
        """The bytes of the model's parts as the model file stores them (its tensors' dtypes; a
        model built without a file: float32 parameters): ``norm`` (the feature normalisation
        every head reads), ``rankers`` (the per-image rankers), ``absolute`` (the scene head),
        ``context`` (the context ranker; 0 without one) and ``backbone`` (the feature extractor
        every method shares, nn-feature included: a fine-tuned one as stored, the ImageNet
        EfficientNet-Lite0 without its classifier as float32; 0 for features without weights)."""

        def size(module: torch.nn.Module | None) -> int:
            if module is None:
                return 0
            return sum(
                4 * p.numel() for p in [*module.parameters(), *module.buffers()] if p.is_floating_point()
            )

        stored = self.stored_bytes
        if "backbone" in stored:
            backbone = stored["backbone"]
        elif self.feature_name.startswith("efficientnet"):
            from relattr_viz.features.efficientnet import EfficientNetLite0

            net = EfficientNetLite0()
            backbone = size(net) - size(net._fc)
        else:
            backbone = 0
        modules = {
            "norm": self._norm,
            "rankers": self._linear,
            "absolute": self._absolute,
            "context": self._context,
        }
        prefix = {"norm": "norm", "rankers": "linear", "absolute": "absolute", "context": "context"}
        out = {k: stored.get(prefix[k], size(m)) if stored else size(m) for k, m in modules.items()}
        return {**out, "backbone": backbone}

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
    path = default_model_path() if path is None else Path(path)
    return model_from_file(read_model_file(path), device)


def model_from_file(file: ModelFile, device: str | None = None) -> AttributeModel:
    """The model of a file already read (:func:`read_model_file`), every part and metadata field
    checked (:func:`parse_model`); for a caller that also uses the file's tensors as read."""
    path = file.path
    parts = parse_model(file.metadata, file.tensors, path)
    model = AttributeModel(path, file.sha256, file.metadata, parts, device=device)
    stored: dict[str, int] = {}
    for name, t in file.tensors.items():  # the bytes of each part as the file stores it
        stored[name.split(".")[0]] = stored.get(name.split(".")[0], 0) + t.numel() * t.element_size()
    model.stored_bytes = stored
    return model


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
