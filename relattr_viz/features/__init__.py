"""Image features for the relative-attribute rankers, pluggable by name.

``get_extractor("efficientnet-lite0")`` or ``get_extractor("gist")`` returns an object with
``name``, ``dim``, ``input_size``, ``fingerprint`` and ``extract(images) -> (B, dim) float32``.
Every extractor applies the same preprocessing (:mod:`relattr_viz.features.preprocess`): gray
uint8 of any size -> square (its ``input_fit``: centre crop or squash) -> ``input_size`` x
``input_size`` (INTER_AREA).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from relattr_viz.batching import batch_slices
from relattr_viz.errors import ConfigError
from relattr_viz.features.preprocess import center_crop_square, preprocess, preprocess_batch
from relattr_viz.progress import Progress

if TYPE_CHECKING:
    from relattr_viz.features.efficientnet import EfficientNetLite0Extractor
    from relattr_viz.features.gist import GistExtractor

__all__ = [
    "EXTRACTORS",
    "FEATURE_DIMS",
    "EfficientNetLite0Extractor",
    "FeatureExtractor",
    "GistExtractor",
    "center_crop_square",
    "extract_batches",
    "extractor_names",
    "get_extractor",
    "preprocess",
    "preprocess_batch",
]


@runtime_checkable
class FeatureExtractor(Protocol):
    """What every feature extractor offers."""

    @property
    def name(self) -> str: ...

    @property
    def dim(self) -> int: ...

    @property
    def input_size(self) -> int: ...

    @property
    def input_fit(self) -> str:
        """How an image is made square first: ``crop`` or ``squash`` (see :mod:`.preprocess`)."""
        ...

    @property
    def fingerprint(self) -> str: ...

    def extract(self, images: Sequence[NDArray[np.generic]]) -> NDArray[np.float32]: ...


def extract_batches(
    extractor: FeatureExtractor,
    images: Sequence[NDArray[np.generic]],
    batch: int,
    progress: Progress | None = None,
) -> NDArray[np.float32]:
    """``(len(images), dim)`` features of ``images``, ``batch`` at a time; ``progress(done, total)``
    after each batch."""
    feats = np.zeros((len(images), extractor.dim), dtype=np.float32)
    for part in batch_slices(len(images), batch):
        feats[part] = extractor.extract(images[part])
        if progress is not None:
            progress(part.stop, len(images))
    return feats


def _efficientnet(device: str | None) -> FeatureExtractor:
    from relattr_viz.features.efficientnet import EfficientNetLite0Extractor

    return EfficientNetLite0Extractor(device=device)


def _efficientnet_layout(device: str | None) -> FeatureExtractor:
    from relattr_viz.features.efficientnet import EfficientNetLite0LayoutExtractor

    return EfficientNetLite0LayoutExtractor(device=device)


def _efficientnet_bands(device: str | None) -> FeatureExtractor:
    from relattr_viz.features.efficientnet import EfficientNetLite0BandsExtractor

    return EfficientNetLite0BandsExtractor(device=device)


def _gist(device: str | None) -> FeatureExtractor:
    from relattr_viz.features.gist import GistExtractor

    return GistExtractor(device=device)


#: Registry: feature name -> factory taking the device (None: CUDA when present, else CPU).
#: The extractors (and torch) are imported on first use, so that importing the preprocessing
#: contract - as convert's worker processes do - stays cheap.
EXTRACTORS: dict[str, Callable[[str | None], FeatureExtractor]] = {
    "efficientnet-lite0": _efficientnet,
    "efficientnet-lite0-layout": _efficientnet_layout,
    "efficientnet-lite0-bands": _efficientnet_bands,
    "gist": _gist,
}


#: Feature dimension of each registered extractor (known without building it; a test checks it).
FEATURE_DIMS: dict[str, int] = {
    "efficientnet-lite0": 1280,
    "efficientnet-lite0-layout": 5952,
    "efficientnet-lite0-bands": 5952,
    "gist": 512,
}


def __getattr__(name: str) -> Any:
    if name == "EfficientNetLite0Extractor":
        from relattr_viz.features.efficientnet import EfficientNetLite0Extractor

        return EfficientNetLite0Extractor
    if name == "GistExtractor":
        from relattr_viz.features.gist import GistExtractor

        return GistExtractor
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def extractor_names() -> tuple[str, ...]:
    """The registered feature names."""
    return tuple(EXTRACTORS)


def get_extractor(name: str, device: str | None = None) -> FeatureExtractor:
    """A new extractor by name; :class:`ConfigError` for an unknown name."""
    try:
        factory = EXTRACTORS[name]
    except KeyError:
        raise ConfigError(
            f"unknown feature extractor {name!r}; expected one of {sorted(EXTRACTORS)}"
        ) from None
    return factory(device)
