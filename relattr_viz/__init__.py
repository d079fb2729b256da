"""relattr-viz: NCLT to MCAP, relative-attribute place recognition, Rerun recordings."""

from relattr_viz.errors import (
    ConfigError,
    DatasetError,
    McapFormatError,
    ModelError,
    OutputError,
    RelattrError,
)
from relattr_viz.grid import NO_CLASS, PlaceGrid

__version__ = "0.1.0"

__all__ = [
    "NO_CLASS",
    "ConfigError",
    "DatasetError",
    "McapFormatError",
    "ModelError",
    "OutputError",
    "PlaceGrid",
    "RelattrError",
    "__version__",
]
