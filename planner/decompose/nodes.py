r"""The node strategy of the optimal decomposition: the NLP on a grid of nodes, re-checked at every waypoint.

The 7 redundant coordinates (platform pose, spindle angle) vary slowly along a course, while the serial
joints follow from them and the task by closed-form IK. So the NLP of :mod:`.nlp` (the problem) runs on
*nodes* spaced
``NlpOptions.grid_step`` along the course (plus every waypoint refinement adds), and each waypoint in
between gets

- the platform pose and spindle angle from a cubic spline through the nodes (in arclength),
- the serial joints from closed-form IK of the task there (so the relative pose is exact), on the branch
  and 2π turn nearest the nodes' joints interpolated linearly.

Every one of the NLP's constraint rows (limits, cranks, tangency, singularity margins, the step bounds and
the clearances) is then evaluated at every waypoint, against the nominal bounds; the node NLP keeps its
rows ``grid_tighten`` inside them so that an active constraint does not dip out between nodes. Waypoints
that still violate become nodes and the NLP is solved again from the filled-in plan, for up to
``grid_rounds`` rounds, after which a solve with a node at every waypoint takes over. The plan returned has
been checked at every waypoint in any case.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicSpline

from constraints.safe_set import joint_issues
from kinematics.errors import UnreachableError

from .global_start import GlobalStartOptions
from .global_start import global_start as _global_start
from .nlp import (
    CLEARANCE_TOL,
    NlpOptions,
    WaypointModel,
    optimal_at_waypoints,
    pose_residuals,
    singularity_sides,
    step_rows,
)
from .result import Decomposition, InfeasiblePlanError, TaskTrajectory
from .rule_based import rule_based
from .stats import GridStats, Residuals, RuleStats, SolveStats, SolveTiming, StartStats

if TYPE_CHECKING:
    from constraints.collision import CollisionModel
    from kinematics.cell import Cell

__all__ = ["fill_between_nodes", "grid_nodes", "optimal"]

CHECK_TOL = 1e-8   # accepted violation of a nominal bound at a waypoint between nodes [row units]
MIN_NODES = 5


def grid_nodes(s: np.ndarray, step: float | None) -> np.ndarray | None:
    """Waypoint indices nearest to an even spacing of about ``step`` [m] along ``s (M,)`` [m], first and
    last included; ``None`` when that would not be sparser than the waypoints themselves."""
    n = len(s)
    if step is None or step <= 0 or n <= MIN_NODES:
        return None
    k = max(math.ceil((s[-1] - s[0]) / step), MIN_NODES - 1)
    targets = np.linspace(s[0], s[-1], k + 1)
    j = np.clip(np.searchsorted(s, targets), 1, n - 1)
    j -= (targets - s[j - 1]) < (s[j] - targets)
    nodes = np.unique(np.r_[0, j, n - 1])
    return None if len(nodes) > 0.7 * n else nodes


def _tightened(opts: NlpOptions) -> NlpOptions:
    t = opts.grid_tighten
    return replace(opts, joint_margin=opts.joint_margin + t, crank_margin=opts.crank_margin + t,
                   wrist_margin=opts.wrist_margin + t, elbow_margin=opts.elbow_margin + t,
                   shoulder_margin=opts.shoulder_margin + t, min_tangency=opts.min_tangency + t,
                   clearance_min=opts.clearance_min + t, step_speed_ratio=opts.step_speed_ratio * (1 - 0.05))


def _subtask(task: TaskTrajectory, nodes: np.ndarray) -> TaskTrajectory:
    return TaskTrajectory(s=task.s[nodes] - task.s[nodes[0]], T_mandrel_roller=task.T_mandrel_roller[nodes],
                          name=task.name, direction=task.direction,
                          branch=None if task.branch is None else np.asarray(task.branch)[nodes])


def _serial_ik(cell: Cell, T_flange: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-branch IK per waypoint (limits not applied); ``(q (M, 6), unreachable (M,) bool)``."""
    robot = cell.robot
    try:
        return robot.ik(T_flange, near=near, apply_limits=False), np.zeros(len(near), bool)
    except UnreachableError:
        q, bad = near.copy(), np.zeros(len(near), bool)
        for i in range(len(near)):
            try:
                q[i] = robot.ik(T_flange[i], near=near[i], apply_limits=False)
            except UnreachableError:
                bad[i] = True
        return q, bad


def fill_between_nodes(
    task: TaskTrajectory, cell: Cell, nodes: np.ndarray, X_nodes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The 13 joints at every waypoint ``(M, 13)`` from the node solution ``X_nodes (K, 13)``: platform and
    spindle by cubic spline in arclength, serial joints by IK of the task. Also returns the waypoints out of
    the robot's reach ``(M,)`` bool (their serial joints are the interpolated guess)."""
    s, sn = task.s, task.s[nodes]
    red = CubicSpline(sn, X_nodes[:, 6:], axis=0)(s)
    red[nodes] = X_nodes[:, 6:]
    near = np.column_stack([np.interp(s, sn, X_nodes[:, k]) for k in range(6)])
    T_flange = cell.flange_target(task.T_mandrel_roller, red[:, :6], red[:, 6])
    q, unreachable = _serial_ik(cell, T_flange, near)
    return np.column_stack([q, red]), unreachable


def _under_resolved(s: np.ndarray, nodes: np.ndarray, X: np.ndarray, opts: NlpOptions) -> np.ndarray:
    """Mid-waypoints of the node intervals where the serial joints bend between the nodes in a way the
    nodes do not show: the filled-in joints leave the cubic spline through the nodes' joints by more than
    ``opts.grid_refine`` [rad]. (The node NLP's differences see only that spline.)"""
    dev = np.abs(X[:, :6] - CubicSpline(s[nodes], X[nodes, :6], axis=0)(s)).max(axis=1)
    worst = np.maximum.reduceat(dev, nodes[:-1])
    mid = (nodes[:-1] + nodes[1:]) // 2
    return mid[(worst > opts.grid_refine) & (np.diff(nodes) > 1)]


def _violations(
    task: TaskTrajectory,
    cell: Cell,
    model: WaypointModel,
    X: np.ndarray,
    unreachable: np.ndarray,
    opts: NlpOptions,
    sides: tuple[float, float, float],
    clearance: CollisionModel | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-waypoint worst violation of the nominal bounds, the rows ``G (M, m)``, their bounds."""
    n = task.n
    G = model.rows(task, X, sides)
    lo, hi = (b.reshape(n, -1) / model.scales for b in model.bounds(opts, n))
    v = np.maximum(lo - G, G - hi).max(axis=1)
    D, bound = step_rows(cell, opts, task.s)
    step = (np.abs(D @ X.reshape(-1)) - bound).reshape(n - 1, -1).max(axis=1)
    v[1:] = np.maximum(v[1:], step)  # both ends: with both as nodes the step is a row of the node NLP
    v[:-1] = np.maximum(v[:-1], step)
    v[unreachable] = np.inf
    if clearance is not None:
        rep = clearance.check(X, opts.clearance_min - CLEARANCE_TOL)
        v[rep.colliding] = np.maximum(v[rep.colliding], opts.clearance_min - rep.min_distance[rep.colliding])
    return v, G, lo, hi


def optimal(
    task: TaskTrajectory,
    cell: Cell,
    options: NlpOptions | None = None,
    warm_start: Decomposition | None = None,
    clearance: CollisionModel | None = None,
    global_start: bool | GlobalStartOptions = True,
) -> Decomposition:
    """Optimal 13-joint decomposition of ``task``: the CasADi/IPOPT NLP of :mod:`.nlp` on the nodes of
    ``options.grid_step`` (every waypoint when ``None``), filled in and re-checked at every waypoint as the
    module docstring says. Returns the decomposition at every waypoint of ``task``, with its margins and
    ``stats`` (:class:`~.stats.SolveStats`; ``stats.grid``: nodes, rounds). Raises
    :class:`InfeasiblePlanError` naming the worst waypoints and constraints when no plan satisfies every
    constraint.

    ``warm_start``: a decomposition of the same task (default: :func:`rule_based`). ``clearance``: a
    :class:`constraints.collision.CollisionModel`; its pairs then keep ``options.clearance_min`` at every
    waypoint (rows linearised where needed, re-solved in rounds). The roller pose relative to the mandrel is
    fixed by the task and every platform-side body turns rigidly with the mandrel, so the bodies rigid with
    the roller (head, bracket, flange housing) keep the clearance the course gives them; the decomposition
    moves only the arm's links (the forearm) relative to the platform.

    ``global_start``: when the warm start is infeasible (:attr:`Decomposition.feasible`), the start is
    :func:`.global_start.global_start`'s best over platform pose, spindle phase and serial branch (the warm
    start itself among them; ``False`` keeps the warm start). ``stats.start`` says which start won; the
    singularity sides are those of the start used.
    """
    opts = options or NlpOptions()
    t0 = time.perf_counter()
    model = WaypointModel.of(cell)
    ws = warm_start if warm_start is not None else rule_based(task, cell)
    search = None
    if global_start is not False and not ws.feasible:
        gopts = global_start if isinstance(global_start, GlobalStartOptions) else GlobalStartOptions()
        ws = _global_start(task, cell, ws, gopts)
        assert isinstance(ws.stats, RuleStats) and ws.stats.global_start is not None
        search = ws.stats.global_start
    sides = singularity_sides(cell, ws.q)
    start = StartStats(
        won="warm_start" if search is None else search.won,
        searched=search is not None,
        sides=sides,
        search=search,
    )
    nodes = grid_nodes(task.s, opts.grid_step)
    if nodes is None:
        d = optimal_at_waypoints(task, cell, opts, ws.joints.T.copy(), sides, clearance, model)
        assert isinstance(d.stats, SolveStats)
        return replace(d, stats=replace(d.stats, grid=GridStats(task.n, 0, True), start=start))
    tight = _tightened(opts)
    X = ws.joints
    nlp_time, iterations = 0.0, 0
    for rounds in range(opts.grid_rounds + 1):
        try:
            dn = optimal_at_waypoints(
                _subtask(task, nodes), cell, tight, X[nodes].T.copy(), sides, clearance, model
            )
        except InfeasiblePlanError as e:
            raise _on_waypoints(e, nodes) from None
        assert isinstance(dn.stats, SolveStats)
        nlp_time += dn.stats.timing.solve_s + dn.stats.timing.build_s
        iterations += dn.stats.ipopt.iterations
        X, unreachable = fill_between_nodes(task, cell, nodes, dn.joints)
        v, G, lo, hi = _violations(task, cell, model, X, unreachable, opts, sides, clearance)
        bad = np.nonzero(v > CHECK_TOL)[0]
        coarse = _under_resolved(task.s, nodes, X, opts) if rounds < opts.grid_rounds else np.zeros(0, int)
        if not len(bad) and not len(coarse):
            break
        nodes = np.union1d(nodes, np.r_[bad, coarse]).astype(int)
    else:  # refinement did not settle: a node at every waypoint, from the filled-in plan
        d = optimal_at_waypoints(task, cell, opts, X.T.copy(), sides, clearance, model)
        assert isinstance(d.stats, SolveStats)
        timing = d.stats.timing._replace(solve_s=time.perf_counter() - t0)
        return replace(
            d,
            stats=replace(
                d.stats, timing=timing, start=start, grid=GridStats(task.n, rounds + 1, True, fallback=True)
            ),
        )
    q, pose, phi = X[:, :6], X[:, 6:12], X[:, 12]
    theta = cell.platform.ik(pose)
    last = dn.stats
    clear = last.clearance
    if clearance is not None:
        clear = clear._replace(min_clearance_m=float(clearance.check(X).min_distance.min()))
    stats = replace(
        last,
        ipopt=last.ipopt._replace(iterations=iterations),
        timing=SolveTiming(time.perf_counter() - t0, last.timing.build_s, nlp_time),
        size=last.size._replace(n_waypoints=task.n),
        residuals=Residuals(float(max(v.max(), 0.0)), *pose_residuals(cell, task, q, pose, phi)),
        clearance=clear,
        grid=GridStats(len(nodes), rounds, False, opts.grid_step),
        start=start,
    )
    return Decomposition(
        task=task,
        q=q,
        pose=pose,
        phi=phi,
        theta=theta,
        method="nlp",
        issues=joint_issues(q, theta, cell),
        margins=model.margins(G, lo, hi, opts),
        stats=stats,
    )


def _on_waypoints(e: InfeasiblePlanError, nodes: np.ndarray) -> InfeasiblePlanError:
    """The node NLP's error with node numbers turned into the task's waypoint numbers."""
    msg = re.sub(r"waypoint (\d+)", lambda m: f"waypoint {int(nodes[int(m.group(1))])}", str(e))
    viol = [(int(nodes[i]), c, v) for i, c, v in e.violations]
    return InfeasiblePlanError(msg, viol, e.result)
