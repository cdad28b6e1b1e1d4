"""The online QP's rows (mink style: one object per constraint): ``l <= A x <= u`` with a fixed pattern;
soft rows (margins) get exact L1 slacks in :class:`planner.online.qp.problem.QpProblem`, hard rows are
physical."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..scalar import ArmFactors
from .context import NX, QpContext

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.platform import Rss6Platform
    from kinematics.serial import SerialRobot

Array = np.ndarray

__all__ = ["CrankRangeLimit", "CrankRateLimit", "ElbowLimit", "Limit", "PlatformBoxLimit",
           "RelativePoseLimit", "SerialBoxLimit", "SerialRateLimit", "ShoulderLimit", "TangencyLimit"]


class Limit(Protocol):
    """Rows ``l <= A x <= u``: a fixed pattern (``cols`` per row), values and bounds filled each cycle."""

    name: str
    n_rows: int
    cols: list[list[int]]
    constant: bool

    def values(self, ctx: QpContext) -> Array: ...

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None: ...


class RelativePoseLimit:
    """Eq. 6-6 linearised: ``Jrel x = e`` (6 rows, dense, state-dependent)."""

    name = "relative_pose"
    n_rows = 6
    constant = False
    soft = False

    def __init__(self) -> None:
        self.cols = [list(range(NX)) for _ in range(6)]

    def values(self, ctx: QpContext) -> Array:
        return ctx.relative_jacobian.reshape(-1)

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None:
        l[:] = ctx.relative_error
        u[:] = ctx.relative_error


class SerialBoxLimit:
    """Soft: the controller box with margin and the wrist margin ``s5 (J5 + dJ5) >= m`` (rows ``M dq``; the
    side ``s5`` = ``sign(J5)`` of the reference). A violated margin costs its L1 slack, it never makes the
    QP infeasible nor demands the whole excess back in one cycle; the rates are :class:`SerialRateLimit`'s."""

    name = "serial_box"
    n_rows = 6
    constant = True
    soft = True

    def __init__(self, robot: SerialRobot, dt: float, margin: float, wrist_margin: float):
        lim = robot.limits
        self.M = lim.M
        self.cols = [[j for j in range(6) if lim.M[i, j] != 0.0] for i in range(6)]
        self._vals = np.concatenate([[lim.M[i, j] for j in c] for i, c in enumerate(self.cols)])
        self.lo = lim.lower + margin
        self.hi = lim.upper - margin
        self.wrist = wrist_margin

    def values(self, ctx: QpContext) -> Array:
        return self._vals

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None:
        np.subtract(self.lo, ctx.controller_joints, out=l)
        np.subtract(self.hi, ctx.controller_joints, out=u)
        if ctx.wrist_side > 0:
            l[4] = max(l[4], self.wrist - ctx.controller_joints[4])
        else:
            u[4] = min(u[4], -self.wrist - ctx.controller_joints[4])


class SerialRateLimit:
    """Hard: the controller joints' rates ``|M dq| <= v dt`` (physical)."""

    name = "serial_rate"
    n_rows = 6
    constant = True
    soft = False

    def __init__(self, robot: SerialRobot, dt: float):
        lim = robot.limits
        self.cols = [[j for j in range(6) if lim.M[i, j] != 0.0] for i in range(6)]
        self._vals = np.concatenate([[lim.M[i, j] for j in c] for i, c in enumerate(self.cols)])
        self.rate = lim.velocity * dt

    def values(self, ctx: QpContext) -> Array:
        return self._vals

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None:
        np.negative(self.rate, out=l)
        u[:] = self.rate


class ElbowLimit:
    """The elbow angle ``q3 + atan2(d4, a3)`` kept ``elbow_margin`` [rad] inside its branch's open interval.

    The angle is the unfolded value of :func:`constraints.singularity.elbow_trigger` (``mode="exact"``), its
    phase from :class:`planner.online.scalar.ArmFactors`. It is kept in [rad] (linear in q3, one row
    ``dq3``) rather than as the constraints' ``elbow_margin`` [m] on the factor ``hypot(a3, d4) ·
    sin(angle)``,
    whose linearisation differs; the margin ``m`` [rad] is the factor margin ``hypot(a3, d4) · sin(m)`` [m].
    """

    name = "elbow"
    n_rows = 1
    constant = True
    soft = True

    def __init__(self, robot: SerialRobot, branch_lo: float, branch_hi: float, margin: float):
        self.phi = ArmFactors.from_robot(robot).phase
        self.lo, self.hi = branch_lo + margin, branch_hi - margin
        self.cols = [[2]]

    def values(self, ctx: QpContext) -> Array:
        return np.ones(1)

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None:
        a = ctx.joints[2] + self.phi
        l[0] = self.lo - a
        u[0] = self.hi - a


class ShoulderLimit:
    """The wrist centre at least ``margin`` [m] from joint 1's axis: ``r + dr . dq >= margin`` with ``r`` the
    constraints' ``|shoulder|`` factor and ``dr`` its gradient (:meth:`QpOffsets.linearise`)."""

    name = "shoulder"
    n_rows = 1
    constant = False
    soft = True

    def __init__(self, margin: float):
        self.margin = margin
        self.cols = [[1, 2]]

    def values(self, ctx: QpContext) -> Array:
        return ctx.shoulder_gradient[1:3]

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None:
        l[0] = self.margin - ctx.shoulder_distance
        u[0] = 1e30                                # OSQP's infinity


class CrankRangeLimit:
    """Soft: the crank range with margin at the *commanded* pose, braking-aware: the step towards a bound
    ``u = Theta dp`` (``Theta = d theta / d pose`` there) is at most what can still be stopped before it,
    ``u + u^2 / (2 a) <= d`` with ``d`` the distance of the commanded crank ``theta_cmd`` to
    ``±(theta_limit - margin)`` and ``a`` [rad per cycle^2] the crank's deceleration the QP's hard rows allow
    (its own ``acceleration dt^2`` and the mover's per-axis offset accelerations through ``Theta``) times
    ``braking``; beyond a bound (``d < 0``) the row asks for the excess back. A one-step QP without this
    reaches a margin at speed and overshoots it by the braking distance (issue 13: 0.6 rad/s, 8 mrad beyond
    the QP's margin, the supervisor holding, on the demo's second course in the uncalibrated world).
    Without ``dt`` the row is the plain range, ``theta_cmd + Theta dp`` in ``±(theta_limit - margin)``."""

    name = "crank_range"
    n_rows = 6
    constant = False
    soft = True

    def __init__(self, platform: Rss6Platform, margin: float, dt: float | None = None,
                 box: Array | None = None, braking: float = 0.5):
        self.lim = platform.params.theta_limit - margin
        self.cols = [list(range(6, 12)) for _ in range(6)]
        self.braking = dt is not None
        # the decelerations counted on [rad per cycle^2] (crank) and [m or rad per cycle^2] (the platform
        # box's axes, through |Theta|): zero without braking
        self.a_crank = 0.0
        self.a_box = np.zeros(6)
        self._a = np.zeros(6)
        if dt is not None:
            self.a_crank = float(platform.params.acceleration) * dt * dt * braking
            if box is not None:
                self.a_box = np.asarray(box, float)[1] * dt * dt * braking

    def values(self, ctx: QpContext) -> Array:
        return ctx.crank_jacobian.reshape(-1)

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None:
        if not self.braking:
            np.subtract(-self.lim, ctx.crank_angles_cmd, out=l)
            np.subtract(self.lim, ctx.crank_angles_cmd, out=u)
            return
        lim, a_crank = self.lim, self.a_crank
        lo, hi = [], []
        # scalar arithmetic on the 6 rows (a numpy version of the same operations took ~15x longer)
        for t, a in zip(ctx.crank_angles_cmd.tolist(),
                        np.dot(np.abs(ctx.crank_jacobian), self.a_box, out=self._a).tolist()):
            if a > a_crank:
                a = a_crank
            d_lo, d_hi = lim + t, lim - t               # distances to the lower and the upper bound
            # the largest step still stopped before the bound: a (sqrt(1 + 2 d / a) - 1) <= d
            lo.append(-(a * (math.sqrt(1.0 + 2.0 * d_lo / a) - 1.0)) if d_lo > 0.0 and a > 0.0 else -d_lo)
            hi.append(a * (math.sqrt(1.0 + 2.0 * d_hi / a) - 1.0) if d_hi > 0.0 and a > 0.0 else d_hi)
        l[:] = lo
        u[:] = hi


class CrankRateLimit:
    """Hard: crank rates and accelerations ``|Theta dp| <= theta_dot dt``, ``|Theta (dp - dp_prev)| <=
    theta_ddot dt^2`` (the intersection; if it is empty — the last rate above the limit — the rate wins)."""

    name = "crank_rate"
    n_rows = 6
    constant = False
    soft = False

    def __init__(self, platform: Rss6Platform, dt: float, safety: float = 1.0):
        P = platform.params
        self.rate = P.velocity * dt * safety
        self.acc = P.acceleration * dt * dt * safety
        self.cols = [list(range(6, 12)) for _ in range(6)]
        self._t = np.zeros(6)
        self._ra = list(zip(np.broadcast_to(self.rate, 6).tolist(), np.broadcast_to(self.acc, 6).tolist()))

    def values(self, ctx: QpContext) -> Array:
        return ctx.crank_jacobian.reshape(-1)

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None:
        lo, hi = [], []
        for p, (r, a) in zip(np.dot(ctx.crank_jacobian, ctx.dp_prev, out=self._t).tolist(), self._ra):
            lo_i, hi_i = max(p - a, -r), min(p + a, r)
            if lo_i > hi_i:
                lo_i = hi_i = min(max(p, -r), r)
            lo.append(lo_i)
            hi.append(hi_i)
        l[:] = lo
        u[:] = hi


class TangencyLimit:
    """Soft: every platform leg's tangency ``sqrt(D_i) / L_i`` at least ``min_tangency`` (linearised at the
    commanded pose: ``value + grad dp >= 0``, the rows of
    :func:`constraints.platform_singularity.tangency_margins` via
    :class:`constraints.cell_margins.CellMargins`).
    Inside ±0.9948 rad a leg can still reach tangency (53 of 64 corner paths do), so the crank box alone is
    not singularity-free."""

    name = "tangency"
    n_rows = 6
    constant = False
    soft = True

    def __init__(self) -> None:
        self.cols = [list(range(6, 12)) for _ in range(6)]

    def values(self, ctx: QpContext) -> Array:
        return ctx.leg_tangency_gradient.reshape(-1)

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None:
        np.negative(ctx.leg_tangency, out=l)
        u[:] = 1e30


class PlatformBoxLimit:
    """Hard: the mover's per-axis box on the platform's *offset* from the plan (6 rows ``dp``): its rate
    ``|dp - dp_plan| <= v dt`` and rate change ``|(dp - dp_plan) - (dp_prev - dp_plan_prev)| <= a dt^2``
    (the mover shapes the offset, the plan's own motion passes; jerk is left to ruckig)."""

    name = "platform_box"
    n_rows = 6
    constant = True
    soft = False

    def __init__(self, box: Array, dt: float):
        self.v = box[0] * dt
        self.a = box[1] * dt * dt
        self.cols = [[6 + j] for j in range(6)]
        self._lo = np.zeros(6)
        self._hi = np.zeros(6)

    def values(self, ctx: QpContext) -> Array:
        return np.ones(6)

    def bounds(self, ctx: QpContext, l: Array, u: Array) -> None:
        prev_off = ctx.dp_prev - ctx.dp_plan_prev
        lo = np.maximum(-self.v, prev_off - self.a, out=self._lo)
        hi = np.minimum(self.v, prev_off + self.a, out=self._hi)
        np.maximum(hi, lo, out=hi)
        np.add(lo, ctx.dp_plan, out=l)
        np.add(hi, ctx.dp_plan, out=u)
