"""What the project's MCAP channels carry beyond their messages: the channel metadata that the
writer stores and the reader (and the stages above it) read back. No protobuf or MCAP here, so
that a stage can name these types without importing the writer."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DescriptorChannelInfo"]


@dataclass(frozen=True)
class DescriptorChannelInfo:
    """What made the descriptors: written as the descriptor channel's metadata."""

    model_name: str
    model_sha256: str
    feature_name: str
    feature_dim: int
    attribute_names: tuple[str, ...]
    absolute_names: tuple[str, ...]

    def to_metadata(self) -> dict[str, str]:
        return {
            "model_name": self.model_name,
            "model_sha256": self.model_sha256,
            "feature_name": self.feature_name,
            "feature_dim": str(self.feature_dim),
            "attribute_names": ",".join(self.attribute_names),
            "absolute_names": ",".join(self.absolute_names),
        }

    @classmethod
    def from_metadata(cls, md: dict[str, str]) -> DescriptorChannelInfo:
        return cls(
            model_name=md["model_name"],
            model_sha256=md["model_sha256"],
            feature_name=md["feature_name"],
            feature_dim=int(md["feature_dim"]),
            attribute_names=tuple(n for n in md["attribute_names"].split(",") if n),
            absolute_names=tuple(n for n in md.get("absolute_names", "").split(",") if n),
        )
