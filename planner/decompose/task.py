"""Task trajectory: the roller pose seen from the mandrel at every waypoint of a course."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from kinematics.errors import InvalidInputError
from kinematics.transforms import as_array

from .result import TaskTrajectory

if TYPE_CHECKING:  # pragma: no cover
    from numpy.typing import ArrayLike

    from planner.paths import Course

__all__ = ["task_from_frames", "task_trajectory"]


def task_from_frames(
    s: ArrayLike, T_mandrel_roller: ArrayLike, name: str = "course", branch: ArrayLike | None = None
) -> TaskTrajectory:
    """A task trajectory from arclengths ``(M,)`` [m] and roller frames ``(M, 4, 4)`` (validated)."""
    s = as_array(s, f"{name}: s")
    T = as_array(T_mandrel_roller, f"{name}: T_mandrel_roller", (4, 4))
    if s.ndim != 1 or T.shape[0] != s.shape[0] or s.shape[0] < 2:
        raise InvalidInputError(
            f"{name}: need M >= 2 waypoints with s (M,) and frames (M, 4, 4); got {s.shape}, {T.shape}"
        )
    ds = np.diff(s)
    if np.any(ds <= 0):
        i = int(np.argmax(ds <= 0))
        raise InvalidInputError(f"{name}: arclength must increase strictly; waypoint {i + 1} does not")
    return TaskTrajectory(
        s=s - s[0], T_mandrel_roller=T, name=name, branch=None if branch is None else np.asarray(branch)
    )


def task_trajectory(course: Course, *, direction: int = 1) -> TaskTrajectory:
    """Roller frames along a course: z = −normal (into the surface), x = lay-up direction, y = z × x.

    ``course`` is a :class:`planner.paths.Course` (anything with ``s``, ``points``, ``tangents``, ``normals``
    in the mandrel frame [m]); ``direction`` +1 lays along the course's tangent, −1 against it (the
    waypoints are then reversed).
    """
    if direction not in (1, -1):
        raise InvalidInputError(f"direction must be +1 or -1, got {direction!r}")
    name = getattr(course, "name", "course") or "course"
    s = as_array(course.s, f"{name}: s")
    p = as_array(course.points, f"{name}: points", (3,))
    t = as_array(course.tangents, f"{name}: tangents", (3,))
    n = as_array(course.normals, f"{name}: normals", (3,))
    branch = getattr(course, "branch", None)
    if direction == -1:
        s, p, t, n = s[-1] - s[::-1], p[::-1], -t[::-1], n[::-1]
        branch = None if branch is None else np.asarray(branch)[::-1]
    z = -n / np.linalg.norm(n, axis=1, keepdims=True)
    x = t - np.sum(t * z, axis=1, keepdims=True) * z
    nx = np.linalg.norm(x, axis=1)
    if np.any(nx < 1e-9):
        i = int(np.argmax(nx < 1e-9))
        raise InvalidInputError(f"{name}: tangent parallel to the normal at waypoint {i}")
    x /= nx[:, None]
    y = np.cross(z, x)
    T = np.zeros((len(s), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = x, y, z, p, 1.0
    task = task_from_frames(s, T, name=name, branch=branch)
    return TaskTrajectory(task.s, task.T_mandrel_roller, name, direction, task.branch)
