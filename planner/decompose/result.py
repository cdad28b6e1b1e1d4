"""Value objects of the decomposition: the task trajectory, waypoint issues, the decomposition itself."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from constraints.safe_set import IssueKind, WaypointIssue
from kinematics.errors import CoafpError

from .stats import RuleStats, SolveStats

Array = np.ndarray

__all__ = ["Decomposition", "InfeasiblePlanError", "IssueKind", "TaskTrajectory", "WaypointIssue"]


@dataclass(frozen=True, eq=False)
class TaskTrajectory:
    """The roller pose seen from the mandrel along a course, in lay-up order.

    Attributes:
        s: ``(M,)`` [m] arclength along the lay-up direction, from 0.
        T_mandrel_roller: ``(M, 4, 4)`` [m] roller frames: z = −surface normal (into the mandrel),
            x = lay-up direction (the course tangent, reversed when ``direction == -1``), y = z × x.
        name: course name.
        direction: +1 when laid along the course's own tangent, −1 when against it.
        branch: ``(M,)`` branch labels (e.g. "A", "B", "C", "junction") or ``None``.
    """

    s: Array
    T_mandrel_roller: Array
    name: str = "course"
    direction: int = 1
    branch: Array | None = None

    @property
    def n(self) -> int:
        """Number of waypoints."""
        return len(self.s)

    @property
    def length(self) -> float:
        """Course length [m]."""
        return float(self.s[-1] - self.s[0])


@dataclass(frozen=True, eq=False)
class Decomposition:
    """The 13 cell joints at every waypoint of a task trajectory (untimed).

    Attributes:
        task: the task trajectory decomposed.
        q: ``(M, 6)`` [rad] serial DH joint variables.
        pose: ``(M, 6)`` [m, rad] platform pose (x, y, z, α, β, γ) of F_t^P in the platform base.
        phi: ``(M,)`` [rad] spindle angle.
        theta: ``(M, 6)`` [rad] crank angles of ``pose``.
        method: ``"rule"`` or ``"nlp"``.
        issues: waypoints outside the safe set (empty for a feasible plan).
        margins: named ``(M,)`` margins (positive = safe) [rad or m].
        stats: how it was made: :class:`~.stats.SolveStats` (the NLP) or :class:`~.stats.RuleStats`.
    """

    task: TaskTrajectory
    q: Array
    pose: Array
    phi: Array
    theta: Array
    method: str
    issues: list[WaypointIssue] = field(default_factory=list)
    margins: dict[str, Array] = field(default_factory=dict)
    stats: SolveStats | RuleStats | None = None

    @property
    def s(self) -> Array:
        """``(M,)`` [m] arclength of the waypoints."""
        return self.task.s

    @property
    def feasible(self) -> bool:
        """True when no issue is blocking (:attr:`IssueKind.blocking`: reach, limits, wrist zone, cranks)."""
        return not any(IssueKind(i.kind).blocking for i in self.issues)

    @property
    def joints(self) -> Array:
        """``(M, 13)`` cell joints (q, pose, phi)."""
        return np.column_stack([self.q, self.pose, self.phi])


class InfeasiblePlanError(CoafpError):
    """No plan satisfies the constraints. ``violations`` lists (waypoint index, constraint, amount) worst
    first."""

    def __init__(
        self, message: str, violations: list[tuple[int, str, float]] | None = None, result: Any | None = None
    ):
        super().__init__(message)
        self.violations = violations or []
        self.result = result
