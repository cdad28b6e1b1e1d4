"""The thesis's online-correction test courses (§7.3) as stationary plans: courses over the Y-shape's crotch.

The thesis's tests lay a course on the Y-shape mandrel whose pre-planned (stationary-platform) trajectory
makes J5 pass its 120 deg limit (Test One) or dip into the wrist zone (Test Two). Here each course is
built in task space and then decomposed for the stationary cell (platform at home, spindle still):

1. a start configuration ``q0`` of the Fanuc with the roller near the mandrel, pressing along the
   direction ``press_dir`` (world) and with J5 at ``j5_start`` (a small least-squares solve, deterministic
   initial guesses);
2. the course: the roller runs along its tangent (x) at the lay-up speed while the surface normal under
   it turns about the bend axis ``b`` by ``beta(s)`` and (for a bump) back — the section of the mandrel
   surface over the crotch between two branches. ``b`` lies in the roller's tangent plane (x-y), so the
   frame stays a surface frame (z = -normal, x = tangent; normal curvature and geodesic torsion, no
   steering); it is the direction of joint 5's axis projected on that plane, so the bend shows up on J5.
   Position: ``p(s) = p0 + R0 int_0^s Rot(b, beta) e_x``, orientation ``R(s) = R0 Rot(b, beta(s))``;
3. the serial joints along it by the closed-form IK branch nearest the previous sample (no limits: the
   plan is allowed to be infeasible, as the thesis's pre-planned paths were).

Not a mandrel model (``planner.mandrels`` is not used): the surface is implied by the course frames.
The experiments ``experiments.joint_limit``, ``.wrist_singularity`` and ``.wrist_crossing`` run the online
policies on these plans; :func:`crop_plan` and :func:`critical_window` cut a plan to its critical part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import least_squares

from kinematics.cell import Cell
from kinematics.transforms import inv_T, make_T, so3_exp

from .plan import CONTROL_PERIOD, Plan
from .simulate.servo import nearest_ik

Array = np.ndarray

__all__ = [
    "JOINT_LIMIT",
    "WRIST_CROSSING",
    "WRIST_DIP",
    "CourseSpec",
    "course_plan",
    "critical_window",
    "crop_plan",
    "default_course_plan",
    "start_configuration",
]


@dataclass(frozen=True)
class CourseSpec:
    """A course over the crotch (see the module docstring).

    Attributes:
        name: label.
        j5_start: J5 at the start (controller convention) [rad].
        bend: peak (bump) or final (step) turn of the normal about the bend axis [rad]; its sign is chosen
            so that the turn moves J5 by about ``j5_change`` (computed).
        j5_change: the intended J5 change at the peak/end [rad] (sets the sign of ``bend``).
        profile: ``"bump"`` (out and back, sin^2) or ``"step"`` (out, smoothstep).
        length: course length [m].
        speed: lay-up speed [m/s].
        ramp: speed ramp at both ends [s].
        press_dir: pressing direction (roller z) at the start, world ``(3,)``.
        tangent_dir: course direction (roller x) at the start, world ``(3,)`` (a soft target).
        offset: roller start point relative to the mandrel origin, world axes ``(3,)`` [m].
        lead: straight part before the bend starts [m].
        j6_start: soft target for J6 at the start [rad] (0 or ±pi put joint 5's axis in the roller's
            tangent plane, so a bend about it is a pure J5 motion; used for the wrist courses).
        planar: also ask J1 = J4 = 0 at the start: with the tangent in the arm's vertical plane every joint
            that moves (J2, J3, J5) turns about parallel axes, so the wrist path stays on one great circle
            through the J5 = 0 pole and a crossing course really crosses it.
    """

    name: str
    j5_start: float
    j5_change: float
    profile: str
    length: float
    speed: float = 0.03
    ramp: float = 1.0
    press_dir: tuple[float, float, float] = (0.0, 0.0, -1.0)
    tangent_dir: tuple[float, float, float] = (0.0, 1.0, 0.0)
    offset: tuple[float, float, float] = (0.0, -0.25, 0.2)
    lead: float = 0.04
    j6_start: float | None = None
    planar: bool = False


JOINT_LIMIT = CourseSpec("joint_limit", math.radians(110.0), math.radians(11.5), "bump", 0.50, speed=0.015)
"""Test One: J5 from 110 deg over the crotch to about 121.4 deg (past the 120 deg limit) and back; the
lay-up speed (15 mm/s) puts J5 at about 0.9 deg/s when it passes the 0.2 deg trigger band."""
WRIST_DIP = CourseSpec("wrist_singularity", math.radians(12.0), math.radians(-10.0), "bump", 0.40,
                       tangent_dir=(-1.0, 0.0, 0.0), offset=(0.2, 0.0, 0.2), j6_start=math.radians(-180.0),
                       planar=True)
"""Test Two: J5 from 12 deg down to about 2 deg (inside |J5| <= 3.5 deg) and back up, same side."""
WRIST_CROSSING = CourseSpec(
    "wrist_crossing",
    math.radians(12.0),
    math.radians(-28.0),
    "step",
    0.45,
    tangent_dir=(-1.0, 0.0, 0.0),
    offset=(0.2, 0.0, 0.2),
    j6_start=math.radians(-180.0),
    planar=True,
)
"""Beyond the thesis: J5 from +12.4 deg through 0 to about -15.6 deg (the wrist flips sides)."""


def start_configuration(spec: CourseSpec, cell: Cell) -> Array:
    """DH joints ``q0 (6,)`` with J5 = ``spec.j5_start``, the roller at the mandrel origin + ``spec.offset``
    pressing along ``spec.press_dir`` and heading along ``spec.tangent_dir`` (weighted least squares over
    the six joints, J5 and the position weighted most; best of fixed initial guesses)."""
    robot = cell.robot
    T_wm = cell.T_world_mandrel(cell.pose_home, 0.0)
    p0 = T_wm[:3, 3] + np.asarray(spec.offset)
    zdir = np.asarray(spec.press_dir, float)
    zdir = zdir / np.linalg.norm(zdir)
    xdir = np.asarray(spec.tangent_dir, float)
    xdir = xdir / np.linalg.norm(xdir)
    T_wr = cell.T_world_robot

    def joints(x: Array) -> Array:
        return robot.dh_from_controller(x)

    def res(x: Array) -> Array:
        T = T_wr @ cell.T_robot_roller(joints(x))
        j6 = 0.0 if spec.j6_start is None else 3.0 * (x[5] - spec.j6_start)
        pl = 3.0 * np.r_[x[0], x[3]] if spec.planar else np.zeros(2)
        return np.r_[
            (T[:3, 3] - p0) * 10.0,
            T[:3, 2] - zdir,
            0.5 * (T[:3, 0] - xdir),
            3.0 * (x[4] - spec.j5_start),
            j6,
            pl,
        ]

    best = None
    for j4 in (-150.0, -90.0, -30.0, 0.0, 30.0, 90.0, 150.0):
        for j3 in (-30.0, 0.0, 30.0):
            for j6 in (-90.0, 0.0, 90.0):
                x0 = np.r_[np.radians([0.0, 20.0, j3, j4]), spec.j5_start, math.radians(j6)]
                s = least_squares(res, x0)
                q = joints(s.x)
                if not robot.within_limits(q, math.radians(5.0)):
                    continue
                if best is None or s.cost < best[0] - 1e-12:
                    best = (s.cost, q)
    if best is None:
        raise RuntimeError(f"{spec.name}: no start configuration inside the limits")
    return best[1]


def _profile(u: Array, kind: str) -> Array:
    u = np.clip(u, 0.0, 1.0)
    if kind == "bump":
        return np.sin(np.pi * u) ** 2
    if kind == "step":
        return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
    raise ValueError(f"profile: 'bump' or 'step', got {kind!r}")


def _arclength_law(spec: CourseSpec, dt: float) -> Array:
    """``s (N,)`` [m] on the time grid: speed ramps up/down with a cosine over ``ramp`` seconds."""
    v, tr = spec.speed, spec.ramp
    T = spec.length / v + tr  # the two half-speed ramps cost tr in total
    t = np.arange(0.0, T + dt / 2, dt)
    vel = np.full_like(t, v)
    up = t < tr
    vel[up] = v * 0.5 * (1 - np.cos(np.pi * t[up] / tr))
    dn = t > T - tr
    vel[dn] = v * 0.5 * (1 - np.cos(np.pi * (T - t[dn]) / tr))
    s = np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt)])
    return s * (spec.length / s[-1])


@lru_cache(maxsize=8)
def default_course_plan(spec: CourseSpec) -> Plan:
    """:func:`course_plan` of ``spec`` for ``Cell.default()``, cached and shared: its arrays are read-only
    (copy one to change it)."""
    plan = course_plan(spec, Cell.default())
    for name in ("t", "s", "q", "pose", "phi", "theta", "T_mandrel_roller"):
        getattr(plan, name).setflags(write=False)
    return plan


def course_plan(spec: CourseSpec, cell: Cell, dt: float = CONTROL_PERIOD) -> Plan:
    """The stationary :class:`Plan` of ``spec`` for ``cell`` (platform at home, spindle at 0)."""
    robot = cell.robot
    pose = np.asarray(cell.pose_home, float)
    q0 = start_configuration(spec, cell)
    T_wm = cell.T_world_mandrel(pose, 0.0)
    T_w_r0 = cell.T_world_robot @ cell.T_robot_roller(q0)
    R0 = T_w_r0[:3, :3]
    z5 = (cell.T_world_robot @ robot.frames(q0)[4])[:3, 2]
    b = R0.T @ z5
    b[2] = 0.0
    b /= np.linalg.norm(b)
    s = _arclength_law(spec, dt)
    T_rb_w = inv_T(cell.T_world_robot)
    T_fr_inv = inv_T(cell.T_flange_roller)

    def decompose(beta: Array) -> tuple[Array, Array]:
        R_loc = so3_exp(b[None, :] * beta[:, None])  # (N, 3, 3) in the start roller frame
        tang = R_loc[:, :, 0]
        ds = np.diff(s)
        p_loc = np.concatenate(
            [np.zeros((1, 3)), np.cumsum(0.5 * (tang[1:] + tang[:-1]) * ds[:, None], axis=0)]
        )
        T_world_roller = T_w_r0 @ make_T(R_loc, p_loc)
        T_rf = T_rb_w @ T_world_roller @ T_fr_inv
        q = np.empty((len(s), 6))
        prev = q0
        for k in range(len(s)):
            prev = nearest_ik(robot, T_rf[k], prev)
            q[k] = prev
        return q, T_world_roller

    # the bend law: J5 should follow j5(0) + j5_change * profile; the course's own travel moves J5 too,
    # so beta is found by a few fixed-point passes beta += (J5_wanted - J5) / gain (gain = dJ5/dbeta at q0)
    def j5_at(beta: float) -> float:
        T = T_w_r0 @ make_T(so3_exp(b * beta))
        return float(robot.controller_from_dh(nearest_ik(robot, T_rb_w @ T @ T_fr_inv, q0))[4])

    probe = math.radians(1.0)
    gain = (j5_at(probe) - j5_at(-probe)) / (2 * probe)
    span = spec.length - 2 * spec.lead
    j5_wanted = robot.controller_from_dh(q0)[4] + spec.j5_change * _profile(
        (s - spec.lead) / span, spec.profile
    )
    beta = (j5_wanted - j5_wanted[0]) / gain
    for _ in range(4):
        q, T_world_roller = decompose(beta)
        err = j5_wanted - robot.controller_from_dh(q)[:, 4]
        if np.abs(err).max() < math.radians(0.05):
            break
        beta = beta + err / gain
    q, T_world_roller = decompose(beta)
    T_mandrel_roller = inv_T(T_wm) @ T_world_roller
    bend = float(beta[np.argmax(np.abs(beta))])
    n = len(s)
    theta0 = cell.platform.ik(pose)
    meta = {
        "course": spec.name,
        "method": "stationary (planner.scenarios)",
        "bend_rad": float(bend),
        "bend_axis_roller": b.tolist(),
        "speed_m_s": spec.speed,
        "length_m": spec.length,
    }
    return Plan(
        t=np.arange(n) * dt,
        s=s,
        q=q,
        pose=np.tile(pose, (n, 1)),
        phi=np.zeros(n),
        theta=np.tile(theta0, (n, 1)),
        T_mandrel_roller=T_mandrel_roller,
        meta=meta,
    )


def crop_plan(plan: Plan, k0: int, k1: int) -> Plan:
    """Samples ``k0 .. k1-1`` of ``plan`` as a plan of its own (time from 0)."""
    k0, k1 = max(int(k0), 0), min(int(k1), plan.n)
    return Plan(
        t=plan.t[k0:k1] - plan.t[k0],
        s=plan.s[k0:k1],
        q=plan.q[k0:k1],
        pose=plan.pose[k0:k1],
        phi=plan.phi[k0:k1],
        theta=plan.theta[k0:k1],
        T_mandrel_roller=plan.T_mandrel_roller[k0:k1],
        meta={**plan.meta, "cropped": [k0, k1]},
    )


def critical_window(plan: Plan, cell: Cell, critical: np.ndarray, pad: float = 1.5) -> tuple[int, int]:
    """First/last sample (± ``pad`` seconds) where the boolean ``critical (N,)`` holds."""
    idx = np.flatnonzero(critical)
    if idx.size == 0:
        return 0, plan.n
    p = round(pad / plan.dt)
    return max(int(idx[0]) - p, 0), min(int(idx[-1]) + p + 1, plan.n)
