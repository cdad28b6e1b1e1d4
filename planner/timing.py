"""Time law of a decomposed course, certified on its 8 ms samples.

What the cell runs are the samples ``t_i = i·dt`` (``i = 0 … N``) this module writes into the
:class:`~planner.plan.Plan`, so the time law is built for them and judged on them:

1. **A smooth task.** The roller pose seen from the mandrel is a C² function of the course arclength ``s``:
   cubic splines through the waypoints' positions and frame axes (z, then x made orthogonal; exact at the
   waypoints), so the roller never turns within one sample (straight chords between waypoints did, and
   the IK joints jumped in velocity at every waypoint). The platform pose follows a shape-preserving (PCHIP)
   interpolation of the waypoints' poses, the spindle a cubic spline.
2. **The actuators along the path.** On a dense arclength grid (``path_step``) the serial joints are the
   exact IK of the smooth task (controller convention, where the datasheet limits apply), the cranks the
   platform's IK; with the spindle and ``s`` itself these 14 coordinates are the path (a cubic spline
   through them) toppra times on a grid every ``grid_step``, under the machines' velocity/acceleration limits
   times ``limit_scale`` and the lay-up speed (the limit of ``ds/dt``, so the roller never moves faster than
   that along the course).
3. **The grid ends on the end.** toppra's duration is stretched to the next multiple of ``dt`` (by less
   than one period; every rate only decreases), so ``t`` is uniform to the last sample, which lies on the
   course's last point at rest. Where a device has a jerk limit (the cranks and the spindle), ``s_i`` is
   then smoothed by a moving average of ``m`` samples (an FIR filter, padded with the rest states: the
   rates become averages and the jerk is bounded by the change of acceleration over ``m·dt``); it lengthens
   the plan by ``(m − 1)·dt``, and still ends on the end.
4. **The samples and their verdict.** At every ``s_i`` the serial joints are re-solved by exact IK of the
   smooth task (so the planned relative pose holds to 1e-9 at every sample), the cranks by the platform's
   IK. :func:`sample_check` then takes the verdict on these samples: positions (limits, wrist zone, crank
   range, reach), and the finite-difference velocity, acceleration and jerk of all 13 actuators and the
   lay-up speed, with the plan held at rest before its first and after its last sample. Where a rate is over
   its limit the path speed is capped around those samples and the law recomputed (up to ``max_rounds``
   times: slowing a stretch down keeps the plan); what is still over makes the plan infeasible, each
   violation naming its kind, joint, sample, time and ratio.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator

from constraints.safe_set import IssueKind, joint_issues
from kinematics.errors import InvalidInputError, UnreachableError

from .check import PlanCheck, Violation, ViolationKind
from .decompose.result import Decomposition, InfeasiblePlanError
from .plan import CONTROL_PERIOD, Plan

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = ["TimingOptions", "time_parameterize", "actuator_limits", "actuators_of", "check_limits",
           "sample_check", "actuator_names", "TaskSpline"]

log = logging.getLogger(__name__)
log.addHandler(logging.NullHandler())

#: relative margin under the lay-up speed given to toppra, so that its solver tolerance never puts a sample
#: over the lay-up speed (numerical, not a process number)
LAYUP_MARGIN = 1e-6


@dataclass(frozen=True)
class TimingOptions:
    """Options of the time law.

    Attributes:
        layup_speed: [m/s] the roller's speed along the course (the largest ``ds/dt``).
        dt: [s] sample period (the controller's 8 ms path-update cycle).
        limit_scale: toppra sees the velocity/acceleration limits times this (< 1: room for what its
            spline and grid do not see; the verdict is taken against the full limits).
        path_acceleration: [m/s²] bound of ``d²s/dt²`` (assumption: 0.5 m/s², the roller's ramp).
        path_step: [m] spacing of the dense path whose exact IK toppra times (assumption: 0.5 mm).
        grid_step: [m] spacing of toppra's grid points along the dense path (assumption: 2 mm; toppra's
            constraints hold at its grid points, the verdict checks every sample).
        max_gridpoints: toppra grid points at most.
        max_rounds: how many times the law may slow stretches down where samples are over a limit.
        slow_window: [m] half-width of the stretch slowed around a sample over a limit (assumption).
        max_fir: the longest moving average of the jerk filter, in samples.
    """

    layup_speed: float = 0.05
    dt: float = CONTROL_PERIOD
    limit_scale: float = 0.9
    path_acceleration: float = 0.5
    path_step: float = 5e-4
    grid_step: float = 2e-3
    max_gridpoints: int = 2000
    max_rounds: int = 6
    slow_window: float = 0.005
    max_fir: int = 250


def actuator_limits(cell: Cell) -> tuple[np.ndarray, np.ndarray]:
    """Velocity ``(13,)`` [rad/s] and acceleration ``(13,)`` [rad/s²] limits of J (6), cranks (6), spindle."""
    lim = cell.robot.limits
    pp = cell.platform.params
    v = np.r_[lim.velocity, np.full(6, pp.velocity), cell.spindle.velocity]
    a = np.r_[lim.acceleration, np.full(6, pp.acceleration), cell.spindle.acceleration]
    return v, a


def jerk_limits(cell: Cell) -> np.ndarray:
    """Jerk limits ``(13,)`` [rad/s³]: ``inf`` for the serial joints (their datasheet gives none), the
    cranks' and the spindle's (assumptions of their data files)."""
    return np.r_[np.full(6, np.inf), np.full(6, cell.platform.params.jerk), cell.spindle.jerk]


def actuator_names() -> tuple[str, ...]:
    """The 13 actuators' names, in the column order of :func:`actuators_of`."""
    return tuple(f"J{i}" for i in range(1, 7)) + tuple(f"crank{i}" for i in range(1, 7)) + ("spindle",)


def actuators_of(cell: Cell, q: np.ndarray, theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``(N, 13)`` actuator coordinates [rad]: controller joints, cranks, spindle."""
    return np.column_stack([cell.robot.controller_from_dh(q), theta, phi])


# ------------------------------------------------------------------------------------------- the smooth task
class TaskSpline:
    """The roller pose seen from the mandrel as a C² function of arclength, through the waypoints.

    Positions and the frame's z and x axes are cubic splines of ``s`` (not-a-knot); at any ``s`` the frame is
    z normalised, x made orthogonal to it and normalised, y = z × x. At the waypoints it is their frames.
    """

    def __init__(self, s: np.ndarray, T_mandrel_roller: np.ndarray):
        s = np.asarray(s, dtype=float)
        T = np.asarray(T_mandrel_roller, dtype=float)
        if len(s) < 2:
            raise InvalidInputError("TaskSpline: needs at least 2 waypoints")
        kind = {} if len(s) >= 4 else {"bc_type": "natural"}
        self.s0, self.s1 = float(s[0]), float(s[-1])
        knots = np.concatenate([T[:, :3, 3], T[:, :3, 2], T[:, :3, 0]], axis=1)
        self._sp = CubicSpline(s, knots, axis=0, **kind)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """``(N, 4, 4)`` [m] roller frames at arclengths ``s (N,)`` [m] (clipped to the course)."""
        Y = self._sp(np.clip(np.asarray(s, dtype=float), self.s0, self.s1))
        p, z, x = Y[:, :3], Y[:, 3:6], Y[:, 6:9]
        z = z / np.linalg.norm(z, axis=1, keepdims=True)
        x = x - np.sum(x * z, axis=1, keepdims=True) * z
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        T = np.zeros((len(Y), 4, 4))
        T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = x, np.cross(z, x), z, p, 1.0
        return T


@dataclass
class _Path:
    """The decomposed course as smooth functions of ``s`` and its dense samples (what toppra times)."""

    task: TaskSpline
    pose: PchipInterpolator
    phi: CubicSpline
    q_ref: CubicSpline  # DH joints through the waypoints: the IK branch to stay on
    s: np.ndarray  # dense arclength grid [m]
    X: np.ndarray  # (K, 14) actuators (controller joints, cranks, spindle) and s


def _ik_near(cell: Cell, T_flange: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact IK of every pose on the branch nearest ``near`` (limits not applied); ``near`` kept and the
    sample marked where a pose is out of reach. Returns ``q (N, 6)`` [rad] and ``reached (N,)``."""
    try:
        return cell.robot.ik(T_flange, near=near, apply_limits=False), np.ones(len(near), bool)
    except UnreachableError:
        q = near.copy()
        ok = np.ones(len(near), bool)
        for i in range(len(q)):
            try:
                q[i] = cell.robot.ik(T_flange[i], near=near[i], apply_limits=False)
            except UnreachableError:
                ok[i] = False
        return q, ok


def _evaluate(cell: Cell, path: _Path, s: np.ndarray) -> dict[str, np.ndarray]:
    """The 13 actuators at arclengths ``s``: exact IK of the smooth task (serial), IK of the pose (cranks)."""
    pose = path.pose(s)
    phi = path.phi(s)
    T_task = path.task(s)
    q, ok = _ik_near(cell, cell.flange_target(T_task, pose, phi), path.q_ref(s))
    theta = cell.platform.ik(pose)
    return {
        "q": q,
        "pose": pose,
        "phi": phi,
        "theta": theta,
        "T": T_task,
        "reached": ok,
        "X": actuators_of(cell, q, theta, phi),
    }


def _build_path(decomp: Decomposition, cell: Cell, opts: TimingOptions) -> _Path:
    s_w = decomp.s
    L = float(s_w[-1] - s_w[0])
    kind = {} if len(s_w) >= 4 else {"bc_type": "natural"}
    path = _Path(
        TaskSpline(s_w, decomp.task.T_mandrel_roller),
        PchipInterpolator(s_w, decomp.pose, axis=0),
        CubicSpline(s_w, decomp.phi, **kind),
        CubicSpline(s_w, decomp.q, axis=0, **kind),
        np.empty(0),
        np.empty((0, 14)),
    )
    k = max(int(math.ceil(L / opts.path_step)) + 1, 2 * len(s_w), 50)
    path.s = np.linspace(s_w[0], s_w[-1], k)
    ev = _evaluate(cell, path, path.s)
    path.X = np.column_stack([ev["X"], path.s])
    return path


# ------------------------------------------------------------------------------------------- the verdict
def _rates(X: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Finite differences of samples ``X (N, k)`` held at rest before the first and after the last.

    Returns velocity ``(N − 1, k)`` (interval i → i+1, credited to sample i + 1), acceleration ``(N, k)``
    (centred on sample i) and jerk ``(N + 1, k)`` (interval i − 1 → i, credited to sample min(i, N − 1)).
    """
    Xp = np.concatenate([X[:1], X[:1], X, X[-1:], X[-1:]])
    v = np.diff(X, axis=0) / dt
    a = np.diff(Xp[1:-1], 2, axis=0) / dt**2
    j = np.diff(Xp, 3, axis=0) / dt**3
    return v, a, j


def _ratio_violations(
    kind: ViolationKind,
    r: np.ndarray,
    val: np.ndarray,
    sample_of: np.ndarray,
    t: np.ndarray,
    names: tuple[str, ...],
    unit_scale: np.ndarray,
) -> list[Violation]:
    out = []
    for i, k in zip(*np.nonzero(r > 1.0)):
        smp = int(sample_of[i])
        out.append(
            Violation(
                kind,
                names[k],
                sample=smp,
                time=float(t[smp]),
                value=float(val[i, k] * unit_scale[k]),
                ratio=float(r[i, k]),
            )
        )
    return out


def _check(
    cell: Cell,
    t: np.ndarray,
    X: np.ndarray,
    s: np.ndarray,
    q: np.ndarray,
    theta: np.ndarray,
    reached: np.ndarray | None,
    layup_speed: float | None,
) -> tuple[list[Violation], dict[str, float], dict[str, np.ndarray]]:
    """Violations, least margins and per-sample worst ratios ``{"velocity", "acceleration", "jerk",
    "layup"}`` (each ``(N,)``) of samples ``X (N, 13)`` on the uniform grid ``t``."""
    n = len(t)
    dt = float(t[1] - t[0]) if n > 1 else CONTROL_PERIOD
    names = actuator_names()
    v_lim, a_lim = actuator_limits(cell)
    j_lim = jerk_limits(cell)
    # edge units of the values: deg for the serial joints and the spindle, rad for the cranks
    unit = np.r_[np.full(6, 180 / np.pi), np.ones(6), 180 / np.pi]
    v, a, j = _rates(X, dt)
    rv, ra, rj = np.abs(v) / v_lim, np.abs(a) / a_lim, np.abs(j) / j_lim
    idx_v = np.arange(1, n)
    idx_a = np.arange(n)
    idx_j = np.minimum(np.arange(n + 1), n - 1)
    viol: list[Violation] = []
    viol += _ratio_violations(ViolationKind.VELOCITY, rv, v, idx_v, t, names, unit)
    viol += _ratio_violations(ViolationKind.ACCELERATION, ra, a, idx_a, t, names, unit)
    viol += _ratio_violations(ViolationKind.JERK, rj, j, idx_j, t, names, unit)
    per = {"velocity": np.zeros(n), "acceleration": np.zeros(n), "jerk": np.zeros(n), "layup": np.zeros(n)}
    if len(rv):
        per["velocity"][1:] = rv.max(axis=1)
    per["acceleration"][:] = ra.max(axis=1)
    np.maximum.at(per["jerk"], idx_j, rj.max(axis=1))
    least: dict[str, float] = {
        "velocity_ratio": float(rv.max()) if len(rv) else 0.0,
        "acceleration_ratio": float(ra.max()),
        "jerk_ratio": float(rj.max()),
    }
    if layup_speed is not None and n > 1:
        sd = np.diff(s) / dt
        rl = sd / layup_speed
        per["layup"][1:] = rl
        least["layup_speed_ratio"] = float(rl.max())
        for i in np.nonzero(rl > 1.0)[0]:
            viol.append(
                Violation(
                    ViolationKind.LAYUP_SPEED,
                    "roller",
                    sample=int(i + 1),
                    time=float(t[i + 1]),
                    value=float(sd[i] * 1e3),
                    ratio=float(rl[i]),
                    detail="mm/s along the course",
                )
            )
    if reached is not None:
        for i in np.nonzero(~reached)[0]:
            viol.append(
                Violation(
                    ViolationKind.OUT_OF_REACH,
                    None,
                    sample=int(i),
                    time=float(t[i]),
                    detail="no IK for the roller pose of this sample",
                )
            )
    for iss in joint_issues(q, theta, cell):
        if not IssueKind(iss.kind).blocking:
            continue
        viol.append(
            Violation(
                ViolationKind(iss.kind), iss.joint, sample=int(iss.index), time=float(t[iss.index]),
                value=iss.value,
            )
        )
    J = cell.robot.controller_from_dh(q)
    lo, hi = cell.robot.limits.lower, cell.robot.limits.upper
    least["joint_limit_margin_deg"] = float(np.rad2deg(np.minimum(J - lo, hi - J).min()))
    least["min_abs_j5_deg"] = float(np.rad2deg(np.abs(J[:, 4]).min()))
    least["crank_margin_rad"] = float(cell.platform.params.theta_limit - np.abs(theta).max())
    return viol, least, per


def sample_check(plan: Plan, cell: Cell, *, layup_speed: float | None = None) -> PlanCheck:
    """The verdict on ``plan``'s samples alone (no waypoint issues): see the module doc, step 4.

    Rates are finite differences of the samples on the plan's grid (which must be uniform), with the plan
    held at rest before its first and after its last sample; ``layup_speed`` [m/s] (default
    ``plan.meta["timing"]["layup_speed_m_s"]`` when there) bounds ``Δs/dt``. A grid that is not uniform is a
    ``grid`` violation.
    """
    if layup_speed is None:
        layup_speed = plan.meta.get("timing", {}).get("layup_speed_m_s")
    viol, least, _ = _check(
        cell,
        plan.t,
        actuators_of(cell, plan.q, plan.theta, plan.phi),
        plan.s,
        plan.q,
        plan.theta,
        None,
        layup_speed,
    )
    viol += _grid_violations(plan.t, plan.dt)
    return PlanCheck.of(viol, least)


def _grid_violations(t: np.ndarray, dt: float) -> list[Violation]:
    if len(t) < 2:
        return []
    err = np.abs(np.diff(t) - dt)
    bad = np.nonzero(err > 1e-12)[0]
    return (
        [
            Violation(
                ViolationKind.GRID,
                None,
                sample=int(bad[0] + 1),
                time=float(t[bad[0] + 1]),
                value=float(np.diff(t)[bad[0]]),
                detail=f"interval differs from dt = {dt} s ({len(bad)} such intervals)",
            )
        ]
        if len(bad)
        else []
    )


def check_limits(plan: Plan, cell: Cell) -> dict[str, float]:
    """The worst finite-difference ratios of ``plan``'s samples (``velocity_ratio``, ``acceleration_ratio``,
    ``jerk_ratio``: ≤ 1 is within) and its largest ``Δs/dt`` [m/s] (``max_layup_speed``); the numbers of
    :func:`sample_check`'s ``least``."""
    least = sample_check(plan, cell).least
    sd = np.diff(plan.s) / plan.dt if plan.n > 1 else np.zeros(1)
    return {
        "velocity_ratio": least["velocity_ratio"],
        "acceleration_ratio": least["acceleration_ratio"],
        "jerk_ratio": least["jerk_ratio"],
        "max_layup_speed": float(sd.max()),
    }


# ------------------------------------------------------------------------------------------- the law
def _toppra(path: _Path, grid: np.ndarray, vlim: np.ndarray, alim: np.ndarray, cap: np.ndarray) -> Any:
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    spline = ta.SplineInterpolator(path.s, path.X)
    base = np.column_stack([-vlim, vlim])

    def vfun(s: float) -> np.ndarray:
        out = base.copy()
        c = float(np.interp(s, path.s, cap))
        out[13] = (-c, c)
        return out

    pc_vel = constraint.JointVelocityConstraintVarying(vfun)
    pc_acc = constraint.JointAccelerationConstraint(
        np.column_stack([-alim, alim]), discretization_scheme=constraint.DiscretizationType.Interpolation
    )
    inst = algo.TOPPRA([pc_vel, pc_acc], spline, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    return inst.compute_trajectory(0.0, 0.0)


def _fir(s: np.ndarray, m: int) -> np.ndarray:
    """Causal moving average of ``m`` samples of ``s (N,)``, held at ``s[0]`` before and ``s[-1]`` after:
    ``N + m − 1`` samples from ``s[0]`` to ``s[-1]``."""
    if m <= 1:
        return s.copy()
    sp = np.concatenate([np.full(m - 1, s[0]), s, np.full(m - 1, s[-1])])
    c = np.concatenate([[0.0], np.cumsum(sp)])
    out = (c[m:] - c[:-m]) / m
    out[0], out[-1] = s[0], s[-1]
    return out


def _fir_length(cell: Cell, X: np.ndarray, dt: float, scale: float) -> int:
    """Samples of the moving average that bring the jerk-limited actuators' jerk under ``scale`` × limit:
    the spread of their acceleration over the plan, spread over ``m·dt``."""
    _, a, _ = _rates(X, dt)
    j_lim = jerk_limits(cell)
    lim = np.isfinite(j_lim)
    spread = a[:, lim].max(axis=0) - a[:, lim].min(axis=0)
    return max(1, int(math.ceil(float(np.max(spread / (scale * j_lim[lim] * dt))))))


def time_parameterize(
    decomp: Decomposition,
    cell: Cell,
    *,
    layup_speed: float | None = None,
    dt: float | None = None,
    options: TimingOptions | None = None,
) -> Plan:
    """Time ``decomp`` under the machines' limits and the lay-up speed, sampled every ``dt`` [s] (module doc).

    The settings come one way: ``layup_speed`` [m/s] and ``dt`` [s] (the others :class:`TimingOptions`'
    defaults; unset: 50 mm/s and :data:`~planner.plan.CONTROL_PERIOD`) or ``options``, which carries both;
    giving ``options`` with either is an :class:`InvalidInputError`.

    Returns a :class:`Plan` on the uniform grid ``t_i = i·dt`` ending at rest on the course's end, with its
    :class:`~planner.check.PlanCheck` taken on those samples (and the decomposition's waypoint issues);
    ``meta["timing"]`` holds the duration, the fraction laid at the nominal speed, the rounds that slowed
    stretches down and the length slowed, the jerk filter's length, the worst ratios and the run times
    (``time_law_s`` in all, ``toppra_s`` of it in toppra).
    Raises :class:`InvalidInputError` for a non-positive speed or period, :class:`InfeasiblePlanError`
    when toppra finds no time law at all.
    """
    if options is not None and (layup_speed is not None or dt is not None):
        raise InvalidInputError(
            "time_parameterize: give layup_speed=/dt= or options=, not both (options carries layup_speed "
            "and dt)"
        )
    if options is not None:
        opts = options
    else:
        d = TimingOptions()
        speed = d.layup_speed if layup_speed is None else layup_speed
        opts = replace(d, layup_speed=speed, dt=d.dt if dt is None else dt)
    if not (opts.layup_speed > 0 and opts.dt > 0):
        raise InvalidInputError(f"layup_speed and dt must be > 0 (got {opts.layup_speed}, {opts.dt})")
    t0 = time.perf_counter()
    path = _build_path(decomp, cell, opts)
    s_end = float(path.s[-1])
    v_lim, a_lim = actuator_limits(cell)
    scale = opts.limit_scale
    vlim = np.r_[v_lim * scale, opts.layup_speed * (1 - LAYUP_MARGIN)]
    alim = np.r_[a_lim * scale, opts.path_acceleration]
    n_grid = int(min(max(math.ceil((s_end - path.s[0]) / opts.grid_step) + 1, 50), opts.max_gridpoints))
    grid = np.linspace(path.s[0], s_end, n_grid)
    cap = np.full(len(path.s), vlim[13])  # the path-speed limit along the dense path [m/s]
    m = 1
    rounds = 0
    t_toppra = 0.0
    state = None
    prev_worst = math.inf
    while True:
        t1 = time.perf_counter()
        traj = _toppra(path, grid, vlim, alim, cap)
        t_toppra += time.perf_counter() - t1
        if traj is None:
            if state is not None:  # the slowed law has no solution: keep the last one (and its verdict)
                log.warning(
                    "%s: toppra found no law after slowing down (round %d); the previous one is kept",
                    decomp.task.name,
                    rounds,
                )
                break
            raise InfeasiblePlanError(
                f"{decomp.task.name}: toppra found no feasible time law (the path demands "
                "more than the velocity/acceleration limits allow)"
            )
        T_law = float(traj.duration)
        n_int = max(1, int(math.ceil(T_law / opts.dt - 1e-9)))
        s_raw = np.clip(traj(np.linspace(0.0, T_law, n_int + 1))[:, 13], path.s[0], s_end)
        s_raw[0], s_raw[-1] = path.s[0], s_end
        s_raw = np.maximum.accumulate(s_raw)
        if rounds == 0:
            ev0 = _evaluate(cell, path, s_raw)
            m = min(_fir_length(cell, ev0["X"], opts.dt, scale), opts.max_fir)
        s_t = _fir(s_raw, m)
        t = opts.dt * np.arange(len(s_t))
        ev = _evaluate(cell, path, s_t)
        viol, least, per = _check(
            cell, t, ev["X"], s_t, ev["q"], ev["theta"], ev["reached"], opts.layup_speed
        )
        state = (t, s_t, ev, viol, least, n_int, T_law, m)
        rate_kinds = (ViolationKind.VELOCITY, ViolationKind.ACCELERATION, ViolationKind.JERK)
        over = [v for v in viol if v.kind in rate_kinds]
        if not over or rounds >= opts.max_rounds:
            break
        rounds += 1
        worst = max(float(per[k].max()) for k in ("velocity", "acceleration", "jerk"))
        if worst >= 0.98 * prev_worst:
            # slowing stretches down did not help (e.g. samples at low speed): lower toppra's limits
            for k, lim_arr in (("velocity", vlim), ("acceleration", alim)):
                if per[k].max() > 1.0:
                    lim_arr[:13] /= 1.05 * float(per[k].max())
        prev_worst = worst
        # slow down around every sample over a limit: the path speed capped at the speed there over the
        # ratio's root (velocity ∝ ṡ, the curvature part of acceleration ∝ ṡ², of jerk ∝ ṡ³)
        sd = np.gradient(s_t, opts.dt)
        worst_jerk_low = 0.0
        w = opts.slow_window + m * opts.dt * opts.layup_speed
        for kind, power in (("velocity", 1.0), ("acceleration", 2.0), ("jerk", 3.0)):
            r = per[kind]
            for i in np.nonzero(r > 1.0)[0]:
                if kind == "jerk" and sd[i] < 0.5 * opts.layup_speed:  # a ramp's jerk: a longer filter
                    worst_jerk_low = max(worst_jerk_low, float(r[i]))
                    continue
                c = 0.95 * max(sd[i], 1e-4 * opts.layup_speed) / r[i] ** (1.0 / power)
                sel = np.abs(path.s - s_t[i]) <= w
                cap[sel] = np.minimum(cap[sel], c)
        if worst_jerk_low > 0.0:
            m = min(int(math.ceil(m * min(worst_jerk_low, 2.0) * 1.1)) + 1, opts.max_fir)
    t, s_t, ev, viol, least, n_int, T_law, m = state
    t_law = time.perf_counter() - t0
    # the waypoints were checked by the decomposition; the samples are checked above
    viol = [
        Violation(ViolationKind(i.kind), i.joint, waypoint=int(i.index), value=i.value)
        for i in decomp.issues
        if IssueKind(i.kind).blocking
    ] + viol
    viol += _grid_violations(t, opts.dt)
    check = PlanCheck.of(viol, least)
    ds = np.diff(s_t)
    sd = ds / opts.dt
    L = max(s_end - float(path.s[0]), 1e-12)
    nominal = float(np.sum(ds[sd >= 0.99 * opts.layup_speed]) / L)
    slowed = float(np.sum(cap < vlim[13]) / max(len(cap) - 1, 1) * L)
    meta = {
        "course": decomp.task.name,
        "method": decomp.method,
        "timing": {
            "duration_s": float(t[-1]),
            "layup_speed_m_s": opts.layup_speed,
            "nominal_fraction": nominal,
            "time_law_s": t_law,
            "toppra_s": t_toppra,
            "gridpoints": n_grid,
            "path_points": len(path.s),
            "limit_scale": opts.limit_scale,
            "rounds": rounds,
            "slowed_length_m": slowed,
            "fir_samples": m,
            "stretch": float(n_int * opts.dt / T_law) if T_law > 0 else 1.0,
            "velocity_ratio": least["velocity_ratio"],
            "acceleration_ratio": least["acceleration_ratio"],
            "jerk_ratio": least["jerk_ratio"],
            "max_layup_speed": float(sd.max()) if len(sd) else 0.0,
        },
        "decomposition": {
            k2: v
            for k2, v in (decomp.stats.to_json() if decomp.stats else {}).items()
            if isinstance(v, (int, float, str, bool))
        },
        "issues": [list(i) for i in decomp.issues[:50]],
        "n_issues": len(decomp.issues),
    }
    if not check.feasible:
        log.warning("%s: %s", decomp.task.name, check.summary())
    return Plan(
        t=t,
        s=s_t,
        q=ev["q"],
        pose=ev["pose"],
        phi=ev["phi"],
        theta=ev["theta"],
        T_mandrel_roller=ev["T"],
        meta=meta,
        check=check,
    )
