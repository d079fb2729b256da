"""The NCLT dataset reader: finding a session's files (:mod:`.session`), its ground truth
(:mod:`.groundtruth`), its Ladybug3 images in a folder or tarball (:mod:`.images`), the session
opened as posed frames (:mod:`.source`) and the per-frame processing (:mod:`.frames`)."""

from relattr_viz.sources.nclt.frames import (
    FrameOptions,
    ProcessedFrame,
    UndistortMap,
    load_u2d,
    process_image,
)
from relattr_viz.sources.nclt.groundtruth import GroundTruth, PoseLookup, PoseStatus, load_groundtruth
from relattr_viz.sources.nclt.images import iter_folder, iter_tarball
from relattr_viz.sources.nclt.session import locate_session, nclt_sessions
from relattr_viz.sources.nclt.source import SessionSource, open_nclt

__all__ = [
    "FrameOptions",
    "GroundTruth",
    "PoseLookup",
    "PoseStatus",
    "ProcessedFrame",
    "SessionSource",
    "UndistortMap",
    "iter_folder",
    "iter_tarball",
    "load_groundtruth",
    "load_u2d",
    "locate_session",
    "nclt_sessions",
    "open_nclt",
    "process_image",
]
