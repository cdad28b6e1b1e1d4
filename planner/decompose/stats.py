"""Typed statistics of a decomposition: what the NLP solve did (:class:`SolveStats`) and how a rule-based
plan was made (:class:`RuleStats`). Their JSON is a view, :meth:`SolveStats.to_json` /
:meth:`RuleStats.to_json`, written where a plan is saved; its keys are the ones plans have always carried."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

__all__ = [
    "ClearanceStats",
    "GlobalStartInfo",
    "GridStats",
    "IpoptStats",
    "ProblemSize",
    "Residuals",
    "RuleStats",
    "SolveStats",
    "SolveTiming",
    "StartScore",
    "StartStats",
]

Sides = tuple[float, float, float]


@dataclass(frozen=True, order=True)
class StartScore:
    """Ranking of a start (lower is better): waypoints with a hard violation, then the summed violation
    [rad], then minus the smallest joint-limit margin [rad] (a tie-break towards the middle of the box)."""

    bad_waypoints: int
    violation: float
    neg_margin: float

    def as_dict(self) -> dict[str, float]:
        return {
            "bad_waypoints": self.bad_waypoints,
            "violation_rad": self.violation,
            "min_joint_margin_rad": -self.neg_margin,
        }


@dataclass(frozen=True)
class GlobalStartInfo:
    """What :func:`planner.decompose.global_start.global_start` tried and which start won.

    ``won``: ``"warm_start"`` or ``"candidate"``; for a candidate, the platform pose held ``(6,)`` [m, rad]
    and its index among the poses tried, the spindle phase [rad] and the first waypoint's IK branch.
    """

    candidates: int
    score: StartScore
    won: str
    platform_pose: tuple[float, ...] | None = None
    platform_pose_index: int | None = None
    phase_rad: float | None = None
    first_branch: int | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"candidates": self.candidates, "score": self.score.as_dict(), "won": self.won}
        if self.won == "candidate":
            out.update(
                platform_pose=list(self.platform_pose or ()),
                platform_pose_index=self.platform_pose_index,
                phase_rad=self.phase_rad,
                first_branch=self.first_branch,
            )
        return out


@dataclass(frozen=True)
class RuleStats:
    """How a rule-based decomposition was made: the spindle rule, the platform pose held ``(6,)`` [m, rad],
    the contact azimuth [rad] (``None`` when not the rule's), and the global start's search when it made
    it."""

    spindle: str
    platform_pose: tuple[float, ...]
    contact_azimuth: float | None = None
    global_start: GlobalStartInfo | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"spindle": self.spindle, "platform_pose": list(self.platform_pose)}
        if self.contact_azimuth is not None:
            out["contact_azimuth"] = self.contact_azimuth
        if self.global_start is not None:
            out["global_start"] = self.global_start.to_json()
        return out


class IpoptStats(NamedTuple):
    """IPOPT's verdict on the (last) solve: its return status, success, iterations; ``accepted_stalled``
    when a failed final step was accepted because the point is feasible on the numeric model."""

    status: str
    success: bool
    iterations: int
    accepted_stalled: bool


class SolveTiming(NamedTuple):
    """Wall times [s]: ``solve_s`` the whole solve (all rounds), ``build_s`` building the (last) NLP,
    ``nlp_s`` the node NLPs' build + solve (``None`` when the NLP ran on every waypoint)."""

    solve_s: float
    build_s: float
    nlp_s: float | None = None


class ProblemSize(NamedTuple):
    """Size of the (last) NLP: waypoints of the task, variables, constraint rows, Jacobian nonzeros."""

    n_waypoints: int
    n_variables: int
    n_constraints: int
    jacobian_nnz: int


class Residuals(NamedTuple):
    """Largest constraint violation [row units] and roller pose errors [m, rad] (numeric model) of the
    plan."""

    max_constraint_violation: float
    max_pos_err_m: float
    max_rot_err_rad: float


class ClearanceStats(NamedTuple):
    """Clearance re-solve rounds, linearised rows added, and the smallest clearance [m] (``None`` without a
    collision model)."""

    rounds: int = 0
    rows: int = 0
    min_clearance_m: float | None = None


NO_CLEARANCE = ClearanceStats()


class GridStats(NamedTuple):
    """The node strategy: nodes of the final NLP, refinement rounds, whether it ran on every waypoint, the
    node spacing [m] (node grids only) and whether the every-waypoint solve took over from refinement."""

    nodes: int
    rounds: int
    every_waypoint: bool
    step_m: float | None = None
    fallback: bool = False

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"nodes": self.nodes, "rounds": self.rounds}
        if self.step_m is not None:
            out["step_m"] = self.step_m
        out["every_waypoint"] = self.every_waypoint
        if self.fallback:
            out["fallback"] = True
        return out


class StartStats(NamedTuple):
    """Which start the NLP used: ``won`` (``"warm_start"`` or ``"candidate"``), whether the global start
    searched, the singularity sides kept (+1/−1 for wrist, elbow, shoulder), and the search itself."""

    won: str
    searched: bool
    sides: Sides
    search: GlobalStartInfo | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = self.search.to_json() if self.search is not None else {"won": self.won}
        out.update(searched=self.searched, sides=list(self.sides))
        return out


@dataclass(frozen=True)
class SolveStats:
    """Statistics of an optimal decomposition (:func:`planner.decompose.optimal`).

    Attributes:
        ipopt: IPOPT's status of the last solve.
        timing: wall times.
        size: the last NLP's size.
        residuals: the plan's constraint violation and pose errors.
        objective: the last NLP's objective value (on its nodes).
        sides: the singularity sides the NLP kept.
        clearance: the clearance rounds.
        grid: the node strategy (``None`` for a bare :func:`~planner.decompose.nlp.optimal_at_waypoints`).
        start: the start used (``None`` for a bare solve).
    """

    ipopt: IpoptStats
    timing: SolveTiming
    size: ProblemSize
    residuals: Residuals
    objective: float
    sides: Sides
    clearance: ClearanceStats = NO_CLEARANCE
    grid: GridStats | None = None
    start: StartStats | None = None

    @property
    def success(self) -> bool:
        """IPOPT's success flag of the last solve."""
        return self.ipopt.success

    @property
    def iterations(self) -> int:
        """IPOPT iterations, summed over the node NLPs' rounds."""
        return self.ipopt.iterations

    def to_json(self) -> dict[str, Any]:
        """The JSON view (the keys plans carry in ``meta``)."""
        out: dict[str, Any] = {
            "status": self.ipopt.status,
            "success": self.ipopt.success,
            "iterations": self.ipopt.iterations,
            "solve_time_s": self.timing.solve_s,
            "build_time_s": self.timing.build_s,
            "n_waypoints": self.size.n_waypoints,
            "n_variables": self.size.n_variables,
            "n_constraints": self.size.n_constraints,
            "max_constraint_violation": self.residuals.max_constraint_violation,
            "max_pos_err_m": self.residuals.max_pos_err_m,
            "max_rot_err_rad": self.residuals.max_rot_err_rad,
            "sides": list(self.sides),
            "objective": self.objective,
            "clearance_rounds": self.clearance.rounds,
            "clearance_rows": self.clearance.rows,
            "jacobian_nnz": self.size.jacobian_nnz,
            "accepted_stalled": self.ipopt.accepted_stalled,
        }
        if self.clearance.min_clearance_m is not None:
            out["min_clearance_m"] = self.clearance.min_clearance_m
        if self.timing.nlp_s is not None:
            out["nlp_time_s"] = self.timing.nlp_s
        if self.grid is not None:
            out["grid"] = self.grid.to_json()
        if self.start is not None:
            out["start"] = self.start.to_json()
        return out
