"""What convert needs of an attribute model (:class:`Describer`), and the adapter of a loaded
:class:`~relattr_viz.attributes.model.AttributeModel` to it. The model (and torch) is imported only
when one is loaded, so that a conversion without descriptors stays light."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from relattr_viz.mcapio.channels import DescriptorChannelInfo

if TYPE_CHECKING:
    from relattr_viz.attributes.model import AttributeModel

__all__ = ["Describer", "ModelDescriber", "load_describer"]


class Describer(Protocol):
    """What convert needs of an attribute model (see :mod:`relattr_viz.attributes`)."""

    @property
    def input_size(self) -> int: ...

    @property
    def input_fit(self) -> str: ...

    def channel_info(self) -> DescriptorChannelInfo: ...

    def describe_prepared(
        self, images: Sequence[npt.NDArray[np.uint8]]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float16]]:
        """(scores (B, M), absolute (B, K), features (B, D)) of square grayscale model inputs."""
        ...


class ModelDescriber:
    """Adapts a loaded :class:`~relattr_viz.attributes.model.AttributeModel` to :class:`Describer`."""

    def __init__(self, model: AttributeModel) -> None:
        self.model = model

    @property
    def input_size(self) -> int:
        return int(self.model.extractor.input_size)

    @property
    def input_fit(self) -> str:
        return str(self.model.extractor.input_fit)

    def channel_info(self) -> DescriptorChannelInfo:
        m = self.model
        return DescriptorChannelInfo(
            model_name=m.name,
            model_sha256=m.sha256,
            feature_name=m.feature_name,
            feature_dim=m.feature_dim,
            attribute_names=tuple(m.attribute_names),
            absolute_names=tuple(m.scene_categories),
        )

    def describe_prepared(
        self, images: Sequence[npt.NDArray[np.uint8]]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float16]]:
        d = self.model.describe(list(images))
        return d.scores, d.absolute, d.features


def load_describer(path: Path | None = None) -> ModelDescriber:
    """The attribute model at ``path`` (the shipped default when None), ready for convert."""
    from relattr_viz.attributes.model import load_model

    return ModelDescriber(load_model(path))
