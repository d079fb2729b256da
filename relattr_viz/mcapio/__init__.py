"""The project's MCAP files: schemas, a writer for convert, and a reader for later stages."""

from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.mcapio.reader import DescriptorArrays, FrameTable, GpsFixes, SessionInfo, SessionReader
from relattr_viz.mcapio.writer import FrameRecord, SessionWriter

__all__ = [
    "DescriptorArrays",
    "DescriptorChannelInfo",
    "FrameRecord",
    "FrameTable",
    "GpsFixes",
    "SessionInfo",
    "SessionReader",
    "SessionWriter",
]
