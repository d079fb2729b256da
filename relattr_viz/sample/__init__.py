"""The built-in sample campus: a generated world, two drives through it, NCLT-layout output.

The project cannot ship NCLT or OSR images, so :func:`generate_sample` renders its own two sessions
(a summer and a winter day) of a small campus inside the paper's workspace grid and writes them the
way NCLT lays them out on disk, so the real reader runs on them unchanged. The campus is laid out
per grid cell (one zone per cell, roads through cell centres) and the winter drive mostly retraces
the summer one in the same direction, so that a place can be recognised across the seasons.
"""

from relattr_viz.sample.campus import build_world
from relattr_viz.sample.generate import (
    DEFAULT_IMAGE_SIZE,
    SampleInfo,
    SessionInfo,
    generate_sample,
    plan_sessions,
)
from relattr_viz.sample.render import Renderer
from relattr_viz.sample.route import Trajectory, drive, follow_route, plan_route
from relattr_viz.sample.season import SUMMER, WINTER, Season
from relattr_viz.sample.world import Block, Building, Ground, Pole, Tree, World, Zone

__all__ = [
    "DEFAULT_IMAGE_SIZE",
    "SUMMER",
    "WINTER",
    "Block",
    "Building",
    "Ground",
    "Pole",
    "Renderer",
    "SampleInfo",
    "Season",
    "SessionInfo",
    "Trajectory",
    "Tree",
    "World",
    "Zone",
    "build_world",
    "drive",
    "follow_route",
    "generate_sample",
    "plan_route",
    "plan_sessions",
]
