"""A global start for the decomposition: search the discrete choices the local NLP cannot change.

The NLP of :mod:`.nlp` is local: it keeps the serial robot's IK branch (shoulder / elbow / wrist), the side
of each singularity (taken from its start) and the spindle's turn count of its warm start. When the warm
start sits on a far branch (the bowl's hoops from 65 mm: J2 ≈ −148°, the wrist in its zone) no option
makes it feasible. :func:`global_start` enumerates, for a course,

- the platform pose (the warm start's and home, or given ones), held along the course;
- the spindle phase: the warm start's spindle profile turned by each of ``phases`` (the contact point moves
  round the spindle axis; for a fixed spindle this is its angle);
- the serial branch: each of the 8 closed-form branches of the first waypoint (with the 2π turn of each
  joint that is inside the limits, or violates them least), followed continuously along the course,

and ranks the candidates by their hard violations at every waypoint: waypoints out of reach, the summed
excess over the controller's joint limits [rad], the wrist zone's depth [rad], the cranks' excess [rad],
and the waypoints on the minority side of a singularity factor (the NLP keeps one side, so a start that
crosses one cannot become feasible locally). The best candidate is returned as a rule-based
:class:`Decomposition` whose ``stats.global_start`` says which choice won and how many were tried.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from constraints.safe_set import WRIST_STOP, IssueKind, WaypointIssue, joint_issues
from constraints.singularity import singularity_factors
from kinematics.errors import InvalidInputError, UnreachableError

from .result import Decomposition, TaskTrajectory
from .rule_based import follow_robot, limit_excess
from .stats import GlobalStartInfo, RuleStats, StartScore

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = ["GlobalStartOptions", "StartScore", "global_start", "start_score"]

OUT_OF_REACH_PENALTY = 10.0   # [rad] counted per unreachable waypoint in the summed violation


@dataclass(frozen=True)
class GlobalStartOptions:
    """What :func:`global_start` enumerates.

    Attributes:
        phases: spindle phase offsets [rad] added to the warm start's spindle profile (default every 30°).
        branches: try every closed-form branch of the first waypoint (else only the warm start's).
        include_home: also try the platform's home pose besides the warm start's.
        wrist_stop: [rad] the wrist zone |J5| <= wrist_stop counted as a violation.
    """

    phases: tuple[float, ...] = tuple(math.radians(a) for a in range(0, 360, 30))
    branches: bool = True
    include_home: bool = True
    wrist_stop: float = WRIST_STOP


def start_score(cell: Cell, q: np.ndarray, theta: np.ndarray, unreachable: Sequence[int] = (),
                wrist_stop: float = WRIST_STOP) -> StartScore:
    """The :class:`StartScore` of serial joints ``q (M, 6)`` [rad] and cranks ``theta (M, 6)`` [rad]."""
    robot = cell.robot
    n = len(q)
    per = limit_excess(robot, q).sum(axis=1)
    J = robot.controller_from_dh(q)
    per = per + np.maximum(wrist_stop - np.abs(J[:, 4]), 0.0)
    per = per + np.maximum(np.abs(theta) - cell.platform.params.theta_limit, 0.0).sum(axis=1)
    f = singularity_factors(robot, q)
    minority = np.zeros(n)
    for v in (f.wrist, f.elbow, f.shoulder):
        side = 1.0 if np.sum(np.sign(v)) >= 0 else -1.0
        minority += np.where(np.sign(v) == -side, np.abs(v), 0.0)
    per = per + minority
    bad = per > 0
    if len(unreachable):
        idx = np.asarray(unreachable, int)
        bad[idx] = True
        per[idx] += OUT_OF_REACH_PENALTY
    margin = np.minimum(J - robot.limits.lower, robot.limits.upper - J).min() if n else 0.0
    return StartScore(int(bad.sum()), round(float(per.sum()), 12), -float(margin))


def _decomposition(task: TaskTrajectory, cell: Cell, q: np.ndarray, pose: np.ndarray, phi: np.ndarray,
                   unreachable: Sequence[int], stats: RuleStats) -> Decomposition:
    theta = np.broadcast_to(cell.platform.ik(pose), (task.n, 6)).copy()
    issues = [WaypointIssue(i, IssueKind.OUT_OF_REACH, None, None) for i in unreachable]
    issues += joint_issues(q, theta, cell)
    return Decomposition(task=task, q=q, pose=np.broadcast_to(pose, (task.n, 6)).copy(), phi=phi, theta=theta,
                         method="rule", issues=sorted(issues), margins={}, stats=stats)


def global_start(task: TaskTrajectory, cell: Cell, warm_start: Decomposition | None = None,
                 options: GlobalStartOptions = GlobalStartOptions(),
                 platform_poses: Sequence[np.ndarray] | None = None) -> Decomposition:
    """The best start for ``task`` over platform pose × spindle phase × serial branch (module docstring).

    ``warm_start``: gives the spindle profile the phases turn and the platform pose (default: the spindle
    still at 0 and home); it is itself a candidate. ``platform_poses``: poses ``(6,)`` [m, rad] to hold
    (default: the warm start's first pose, and home when ``options.include_home``).
    """
    robot = cell.robot
    home = cell.pose_home
    if warm_start is not None and warm_start.task.n != task.n:
        raise InvalidInputError(f"global_start: warm start has {warm_start.task.n} waypoints, task "
                                f"{task.name!r} has {task.n}")
    phi_base = np.zeros(task.n) if warm_start is None else np.asarray(warm_start.phi, float)
    if platform_poses is None:
        poses = [home if warm_start is None else np.asarray(warm_start.pose[0], float)]
        if options.include_home and not np.allclose(poses[0], home):
            poses.append(home)
    else:
        poses = [np.asarray(p, float) for p in platform_poses]
    best: tuple[StartScore, Any] | None = None
    tried = 0
    if warm_start is not None:
        sc = start_score(
            cell,
            warm_start.q,
            warm_start.theta,
            [i.index for i in warm_start.issues if i.kind == IssueKind.OUT_OF_REACH],
            options.wrist_stop,
        )
        best = (sc, ("warm_start", warm_start))
        tried += 1
    for k, pose in enumerate(poses):
        try:
            theta = cell.platform.ik(pose)
        except UnreachableError:
            continue
        for dphi in options.phases:
            phi = phi_base + dphi
            T_flange = cell.flange_target(task.T_mandrel_roller, np.broadcast_to(pose, (task.n, 6)), phi)
            if options.branches:
                Q, ok = robot.ik_all(T_flange[0])
                starts = [Q[b] for b in range(8) if ok[b]]
                labels = [b for b in range(8) if ok[b]]
            else:
                starts, labels = [robot.home if warm_start is None else warm_start.q[0]], [-1]
            seen: list[np.ndarray] = []
            for b, q0 in zip(labels, starts):
                q, unreachable = follow_robot(cell, T_flange, q0)
                if any(np.allclose(q[0], s, atol=1e-9) for s in seen):
                    continue  # two branches mapped to the same start
                seen.append(q[0])
                tried += 1
                sc = start_score(
                    cell, q, np.broadcast_to(theta, (task.n, 6)), unreachable, options.wrist_stop
                )
                if best is None or sc < best[0]:
                    best = (sc, ("candidate", (pose, phi, q, unreachable, k, float(dphi), b)))
    if best is None:
        raise InvalidInputError(
            f"global_start: no platform pose of {task.name!r} is reachable by the platform"
        )
    sc, (kind, payload) = best
    if kind == "warm_start":
        d = payload
        info = GlobalStartInfo(candidates=tried, score=sc, won="warm_start")
        base = (
            d.stats
            if isinstance(d.stats, RuleStats)
            else RuleStats("warm_start", tuple(np.asarray(d.pose[0]).tolist()))
        )
        return Decomposition(
            task=d.task,
            q=d.q,
            pose=d.pose,
            phi=d.phi,
            theta=d.theta,
            method=d.method,
            issues=d.issues,
            margins=d.margins,
            stats=replace(base, global_start=info),
        )
    pose, phi, q, unreachable, k, dphi, b = payload
    info = GlobalStartInfo(
        candidates=tried,
        score=sc,
        won="candidate",
        platform_pose=tuple(np.asarray(pose).tolist()),
        platform_pose_index=k,
        phase_rad=dphi,
        first_branch=b,
    )
    stats = RuleStats("warm_start_profile+phase", tuple(np.asarray(pose).tolist()), global_start=info)
    return _decomposition(task, cell, q, pose, phi, unreachable, stats)
