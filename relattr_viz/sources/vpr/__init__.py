"""The VPR image-folder reader: the VPR datasets downloader's ``@east@north@...@.ext`` names."""

from relattr_viz.sources.vpr.folder import (
    check_not_dataset_root,
    default_session_name,
    detect_folder,
    find_session_folders,
    list_images,
    looks_like_vpr_folder,
)
from relattr_viz.sources.vpr.names import VprName, format_name, is_vpr_name, parse_name, parse_timestamp
from relattr_viz.sources.vpr.source import VprSource, open_vpr_folder

__all__ = [
    "VprName",
    "VprSource",
    "check_not_dataset_root",
    "default_session_name",
    "detect_folder",
    "find_session_folders",
    "format_name",
    "is_vpr_name",
    "list_images",
    "looks_like_vpr_folder",
    "open_vpr_folder",
    "parse_name",
    "parse_timestamp",
]
