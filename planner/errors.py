"""Planner-level errors (all derive from :class:`kinematics.errors.CoafpError`).

The ones caused by the caller's input also derive from :class:`ValueError`. Other planner parts add
their errors here.
"""

from __future__ import annotations

from kinematics.errors import CoafpError

__all__ = ["MandrelError", "MeshError", "PathError", "PlannerError"]


class PlannerError(CoafpError):
    """Base class of the planner's errors."""


class MandrelError(PlannerError, ValueError):
    """A mandrel cannot be built or queried: bad dimension, unreadable or non-manifold mesh, bad query."""


class MeshError(MandrelError):
    """A mesh file cannot be read, is empty, or is not an edge-manifold, consistently oriented surface."""


class PathError(PlannerError, ValueError):
    """A fiber path cannot be planned from the given input (start off the surface, zero direction,
    course width <= 0, unknown option, ...). The message names the argument and, where it applies,
    the arclength or index where planning failed."""
