"""coafp.kinematics: transforms, serial robots, the 6-RSS platform, the spindle and the cell.

Public surface (DESIGN.md)::

    from kinematics import fanuc_m20ia, denso_vp6242g, Rss6Platform, Cell
"""

from .cell import Cell, Spindle
from .errors import CoafpError, ConvergenceError, InvalidInputError, UnreachableError
from .platform import PlatformParams, PlatformUnreachableError, Rss6Platform, reach_ranges
from .serial import SerialRobot, denso_vp6242g, fanuc_m20ia

__all__ = [
    "Cell", "Spindle", "SerialRobot", "fanuc_m20ia", "denso_vp6242g", "Rss6Platform", "PlatformParams",
    "reach_ranges", "CoafpError", "ConvergenceError", "InvalidInputError", "UnreachableError",
    "PlatformUnreachableError",
]
