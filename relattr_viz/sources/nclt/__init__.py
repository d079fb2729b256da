"""The NCLT dataset reader: sessions, ground truth, and Ladybug3 frames."""

from relattr_viz.sources.nclt.frames import (
    FrameOptions,
    ProcessedFrame,
    UndistortMap,
    load_u2d,
    process_image,
)
from relattr_viz.sources.nclt.groundtruth import GroundTruth, PoseLookup, PoseStatus, load_groundtruth
from relattr_viz.sources.nclt.images import iter_folder, iter_tarball
from relattr_viz.sources.nclt.session import locate_session
from relattr_viz.sources.nclt.source import SessionSource
from relattr_viz.sources.types import RawFrame

__all__ = [
    "FrameOptions",
    "GroundTruth",
    "PoseLookup",
    "PoseStatus",
    "ProcessedFrame",
    "RawFrame",
    "SessionSource",
    "UndistortMap",
    "iter_folder",
    "iter_tarball",
    "load_groundtruth",
    "load_u2d",
    "locate_session",
    "process_image",
]
