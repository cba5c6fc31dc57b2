"""Arc-length parameterised reference paths and the closest-point tracker (Section IV-C)."""

from nsb_transport.paths.paths import (
    HelixPath,
    LinePath,
    Path,
    ReparameterisedPath,
    circle_path,
    figure_eight_path,
    waypoint_path,
)
from nsb_transport.paths.tracker import ClosestPointTracker

__all__ = [
    "ClosestPointTracker",
    "HelixPath",
    "LinePath",
    "Path",
    "ReparameterisedPath",
    "circle_path",
    "figure_eight_path",
    "waypoint_path",
]
