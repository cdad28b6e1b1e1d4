"""The thesis's rule-based decomposition (§6.4.2): platform still, spindle takes the rotation, robot follows.

Rules:
- the platform holds one pose (home, or a fixed offset such as the bowl simulation's 4° / 13 mm / 8 mm);
- the spindle: ``"follow"`` turns the mandrel so that the contact point always faces the robot (a spiral
  becomes spindle rotation + a line for the robot, Fig. 6.9; a hoop becomes pure spindle rotation);
  ``"split"`` takes the fraction ``split`` of the lay-up direction's rotation about the spindle axis
  (the α = β + ω split of planar curves, Fig. 6.10, with β the spindle's share); ``"fixed"`` holds φ0;
- the robot follows with ``ik(near=previous)`` (Eq. 3-21) on one continuous branch; it starts on the branch
  inside the limits nearest ``q0`` or, where no branch of the first waypoint is inside the limits, on the
  branch that violates them least (so the issues name the joints that really bind).
Every waypoint where the robot leaves its reach, crosses a joint limit (or comes within the trigger of one),
enters the wrist zone, or a crank leaves its range is reported with the joint's name.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from constraints.safe_set import IssueKind, ThresholdOptions, WaypointIssue, joint_issues
from kinematics.errors import InvalidInputError, UnreachableError
from kinematics.transforms import T_from_pose, as_array, inv_T

from .result import Decomposition, TaskTrajectory
from .stats import RuleStats

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell
    from kinematics.serial import SerialRobot

__all__ = ["follow_robot", "least_violating_branch", "limit_excess", "rule_based", "spindle_follow"]


def limit_excess(robot: SerialRobot, q: np.ndarray) -> np.ndarray:
    """``(..., 6)`` [rad] how far each controller joint of DH joints ``q (..., 6)`` lies outside its range
    (0 inside)."""
    J = robot.controller_from_dh(q)
    return np.maximum(np.maximum(robot.limits.lower - J, J - robot.limits.upper), 0.0)


def least_violating_branch(robot: SerialRobot, T_flange: np.ndarray, near: np.ndarray) -> np.ndarray:
    """DH joints ``(6,)`` of flange pose ``T_flange (4, 4)`` (robot base) on the branch, and 2π turn of each
    joint, whose summed excess over the controller's limits is least (ties: nearest ``near``). Raises
    :class:`UnreachableError` (``out_of_reach``) when no branch exists."""
    Q, ok = robot.ik_all(T_flange)
    if not ok.any():
        raise UnreachableError("flange pose out of reach", reason="out_of_reach")
    best: np.ndarray | None = None
    key: tuple[float, float] | None = None
    for q in Q[ok]:
        q = q.copy()
        for j in range(6):                       # each joint's 2π turn that lowers the excess
            trial = [q.copy() for _ in range(3)]
            for t, k in zip(trial, (-1, 0, 1)):
                t[j] += 2 * np.pi * k
            ex = [float(limit_excess(robot, t).sum()) for t in trial]
            q = trial[int(np.argmin(ex))]
        score = (round(float(limit_excess(robot, q).sum()), 12), float(np.abs(q - near).sum()))
        if key is None or score < key:
            best, key = q, score
    assert best is not None
    return best


def follow_robot(cell: Cell, T_flange: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """The robot along flange poses ``T_flange (M, 4, 4)``: the first waypoint on the branch inside the
    limits nearest ``q0 (6,)`` (the least-violating branch when none is inside), then on the continuous
    branch (nearest the previous waypoint, limits or not). Returns ``q (M, 6)`` and the waypoints out of
    reach (there ``q`` repeats the previous waypoint)."""
    robot = cell.robot
    n = len(T_flange)
    q = np.empty((n, 6))
    near = np.asarray(q0, float)
    unreachable: list[int] = []
    for i in range(n):
        try:
            if i == 0:
                try:
                    q[i] = robot.ik(T_flange[i], near=near, apply_limits=True)
                except UnreachableError as e:
                    if e.reason != "outside_limits":
                        raise
                    q[i] = least_violating_branch(robot, T_flange[i], near)
            else:
                q[i] = robot.ik(T_flange[i], near=near, apply_limits=False)
        except UnreachableError:
            unreachable.append(i)
            q[i] = near
        near = q[i]
    return q, unreachable


def _azimuth_of_robot(cell: Cell, pose: np.ndarray) -> float:
    """Azimuth [rad] about the top's z axis, in F_t^P, of the direction towards the robot base."""
    T_top_world = inv_T(cell.T_world_platform @ T_from_pose(pose))
    p = T_top_world @ np.r_[cell.T_world_robot[:3, 3], 1.0]
    return float(np.arctan2(p[1], p[0]))


def spindle_follow(cell: Cell, task: TaskTrajectory, pose: np.ndarray, phi0: float | None = None,
                   contact_azimuth: float = 0.0) -> np.ndarray:
    """Spindle angles ``(M,)`` [rad] that turn each contact point towards the robot (continuous), or to
    ``contact_azimuth`` [rad] round the spindle axis from the robot-facing direction (counter-clockwise
    seen from above F_t^P)."""
    face = _azimuth_of_robot(cell, pose) + float(contact_azimuth)
    p_top = (cell.T_top_mandrel[:3, :3] @ task.T_mandrel_roller[:, :3, 3].T).T + cell.T_top_mandrel[:3, 3]
    radius = np.hypot(p_top[:, 0], p_top[:, 1])
    az = np.arctan2(p_top[:, 1], p_top[:, 0])
    phi = np.empty(task.n)
    prev = face - az[0] if phi0 is None else phi0
    for i in range(task.n):
        if radius[i] > 1e-3:
            target = face - az[i]
            prev = prev + np.remainder(target - prev + np.pi, 2 * np.pi) - np.pi
        phi[i] = prev
    return phi


def _spindle_split(cell: Cell, task: TaskTrajectory, phi0: float, split: float) -> np.ndarray:
    x = np.einsum("ij,njk->nik", cell.T_top_mandrel[:3, :3], task.T_mandrel_roller[:, :3, :3])[:, :, 0]
    ang = np.unwrap(np.arctan2(x[:, 1], x[:, 0]))
    return phi0 - split * (ang - ang[0])


def rule_based(
    task: TaskTrajectory,
    cell: Cell,
    platform_pose: np.ndarray | None = None,
    spindle: str = "follow",
    phi0: float | None = None,
    split: float = 0.5,
    q0: np.ndarray | None = None,
    thresholds: ThresholdOptions | None = None,
    contact_azimuth: float = 0.0,
) -> Decomposition:
    """Decompose ``task`` the thesis's way; returns the decomposition with its ``issues`` (never raises for
    an unreachable waypoint: there ``q`` repeats the previous waypoint and an ``out_of_reach`` issue is set).

    ``platform_pose (6,)`` [m, rad] (default home); ``spindle`` in ``{"follow", "split", "fixed"}``;
    ``q0 (6,)`` the robot's configuration before the first waypoint (default: the controller's zero);
    ``contact_azimuth`` [rad] where ``"follow"`` holds the contact point, from the robot-facing direction.
    """
    pose = cell.pose_home.copy() if platform_pose is None else as_array(platform_pose, "platform_pose", (6,))
    if spindle == "follow":
        phi = spindle_follow(cell, task, pose, phi0, contact_azimuth)
    elif spindle == "split":
        phi = _spindle_split(cell, task, 0.0 if phi0 is None else phi0, split)
    elif spindle == "fixed":
        phi = np.full(task.n, 0.0 if phi0 is None else float(phi0))
    else:
        raise InvalidInputError(f"spindle must be one of 'follow', 'split', 'fixed'; got {spindle!r}")
    theta0 = cell.platform.ik(pose)
    T_flange = cell.flange_target(task.T_mandrel_roller, pose, phi)
    robot = cell.robot
    # The first waypoint takes the nearest branch inside the limits (the least-violating one if none is);
    # after that the robot stays on the continuous branch (nearest to the previous waypoint, limits or not):
    # a mid-course branch switch (a 180° wrist flip) cannot be executed while laying, so a limit crossing is
    # reported instead.
    q, unreachable = follow_robot(cell, T_flange, robot.home if q0 is None else as_array(q0, "q0", (6,)))
    issues: list[WaypointIssue] = [WaypointIssue(i, IssueKind.OUT_OF_REACH, None, None) for i in unreachable]
    theta = np.broadcast_to(theta0, (task.n, 6)).copy()
    thresholds = thresholds or ThresholdOptions()
    issues += joint_issues(q, theta, cell, thresholds=thresholds)
    J = robot.controller_from_dh(q)
    margins = {
        "joint_limit": np.minimum(J - robot.limits.lower, robot.limits.upper - J).min(axis=1),
        "wrist": np.abs(J[:, 4]) - thresholds.wrist_stop,
        "crank": cell.platform.params.theta_limit - np.abs(theta).max(axis=1),
    }
    return Decomposition(
        task=task,
        q=q,
        pose=np.broadcast_to(pose, (task.n, 6)).copy(),
        phi=phi,
        theta=theta,
        method="rule",
        issues=sorted(issues),
        margins=margins,
        stats=RuleStats(spindle, tuple(pose.tolist()), float(contact_azimuth)),
    )
