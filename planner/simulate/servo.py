"""Servo models of the simulated cell: joint servos with lag and rate limits, the Fanuc controller's stops.

Discrete time at the controller period ``dt`` [s]. A :class:`JointServo` follows a stream of position
commands with velocity feed-forward (the difference of successive commands) and a first-order correction
of the tracking error with time constant ``tau`` [s] (the per-joint lag), then limits the acceleration and
the rate::

    v_des = (c_k - c_{k-1}) / dt + (1 - exp(-dt / tau)) (c_{k-1} - x_k) / dt
    v_k   = clip(v_des, v_{k-1} -+ a_max dt, -+ v_max),    x_{k+1} = x_k + v_k dt

so a smooth command is tracked one cycle late with no steady lag, and an error decays with ``tau``.

:class:`SerialController` is the robot controller: Cartesian flange target -> nearest IK branch (no
limits applied; the servo enforces them) -> joint servo in the controller convention. It stops like the
Fanuc: when a joint would pass a position limit (the joint stops *at* the limit) and when ``|J5| <=
wrist_zone`` (3.5 deg, §7.3.2); the stop is reported as a :class:`Fault` with its time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from constraints.safe_set import WRIST_STOP
from kinematics.errors import InvalidInputError, UnreachableError
from kinematics.serial import SerialRobot, wrap_angle

Array = np.ndarray

__all__ = ["WRIST_ZONE", "Fault", "JointServo", "SerialController", "nearest_ik"]

WRIST_ZONE = WRIST_STOP
"""The Fanuc stops when |J5| <= 3.5 deg (wrist singularity zone, thesis §7.3.2) [rad]."""


def nearest_ik(robot: SerialRobot, T_base_flange: Array, near: Array) -> Array:
    """The IK branch of ``T_base_flange (4, 4)`` nearest ``near (6,)`` (DH, [rad]), unwrapped to ``near``.

    Joint limits are *not* applied (the servo enforces them, as the real controller does). Raises
    :class:`UnreachableError` if no branch exists (wrist centre out of reach).
    """
    Q, ok = robot.ik_all(T_base_flange, check=False)
    if not ok.any():
        raise UnreachableError(f"{robot.name}: flange target out of reach", reason="out_of_reach")
    Q = near + wrap_angle(Q - near)
    cost = np.where(ok, np.abs(Q - near).sum(axis=-1), np.inf)
    return Q[int(np.argmin(cost))]


class JointServo:
    """Position servo of ``n`` joints (see the module docstring).

    Args:
        tau: ``(n,)`` or scalar error time constant [s] (> 0).
        v_max: ``(n,)`` rate limits [unit/s] (> 0).
        a_max: ``(n,)`` acceleration limits [unit/s^2] (> 0).
        dt: period [s].
        feedforward: with the velocity feed-forward (default); without it the servo is a plain first-order
            lag (``v_des = (1 - exp(-dt/tau)) (c_k - x_k) / dt``): a moving command is followed ``v tau``
            behind.
            A number in (0, 1] is the feed-forward's gain ``g`` (``v_des = g (c_k - c_{k-1}) / dt + ...``: a
            non-ideal feed-forward, a moving command is followed about ``(1 - g) v tau`` behind).
    """

    def __init__(
        self, tau: ArrayLike, v_max: ArrayLike, a_max: ArrayLike, dt: float, feedforward: bool | float = True
    ):
        v = np.atleast_1d(np.asarray(v_max, float))
        n = v.shape[0]
        self.tau = np.broadcast_to(np.asarray(tau, float), (n,)).copy()
        self.v_max = v.copy()
        self.a_max = np.broadcast_to(np.asarray(a_max, float), (n,)).copy()
        for name, a in (("tau", self.tau), ("v_max", self.v_max), ("a_max", self.a_max)):
            if not np.all(np.isfinite(a) & (a > 0)):
                raise InvalidInputError(f"JointServo.{name}: must be positive and finite, got {a}")
        if not dt > 0:
            raise InvalidInputError(f"JointServo.dt: must be > 0, got {dt}")
        self.dt = float(dt)
        self.n = n
        ff = float(feedforward)
        if not 0.0 <= ff <= 1.0:
            raise InvalidInputError(
                f"JointServo.feedforward: expected a bool or a gain in [0, 1], got {feedforward}"
            )
        self.feedforward = ff
        self._alpha = 1.0 - np.exp(-self.dt / self.tau)
        self.reset(np.zeros(n))

    def reset(self, x0: ArrayLike) -> None:
        """Start at rest at ``x0 (n,)`` with the command equal to the position."""
        self.x = np.array(x0, dtype=float).reshape(self.n)
        self.v = np.zeros(self.n)
        self._c_prev = self.x.copy()

    def step(self, cmd: ArrayLike) -> Array:
        """Advance one period towards the command ``cmd (n,)``; returns the new position (a copy)."""
        c = np.asarray(cmd, float)
        dt = self.dt
        if self.feedforward:
            v_des = self.feedforward * (c - self._c_prev) / dt + self._alpha * (self._c_prev - self.x) / dt
        else:
            v_des = self._alpha * (c - self.x) / dt
        v = np.clip(v_des, self.v - self.a_max * dt, self.v + self.a_max * dt)
        v = np.clip(v, -self.v_max, self.v_max)
        self.x = self.x + v * dt
        self.v = v
        self._c_prev = c.copy()
        return self.x.copy()


@dataclass(frozen=True)
class Fault:
    """Why and when the serial robot stopped.

    Attributes:
        t: time of the stop [s].
        kind: ``"joint_limit"``, ``"wrist_singularity"`` or ``"unreachable"``.
        joint: 1-based controller joint (``None`` for ``unreachable``).
        value: that joint's controller value at the stop [rad].
        source: ``"controller"`` (the robot's own stop) or ``"supervisor"`` (the corrector's safety
            supervisor held the serial target: nothing beyond its checks was commanded).
    """

    t: float
    kind: str
    joint: int | None
    value: float
    source: str = "controller"


class SerialController:
    """The serial robot's controller: Cartesian target -> nearest IK -> joint servo, with the Fanuc's stops.

    The servo runs in the controller convention ``J = M q + c`` (limits and speeds of Table 4-1 and the
    datasheet). ``tau`` is the per-joint lag [s]; ``feedforward`` the servo's feed-forward
    (:class:`JointServo`). ``robot`` is the controller's (nominal) model: its IK is what the controller
    computes, whatever the real arm.
    """

    def __init__(
        self,
        robot: SerialRobot,
        dt: float,
        tau: ArrayLike = 0.012,
        wrist_zone: float = WRIST_ZONE,
        feedforward: bool | float = True,
    ):
        self.robot = robot
        lim = robot.limits
        self.servo = JointServo(tau, lim.velocity, lim.acceleration, dt, feedforward=feedforward)
        self.lower, self.upper = lim.lower.copy(), lim.upper.copy()
        self.wrist_zone = float(wrist_zone)
        self.fault: Fault | None = None

    def reset(self, q0: ArrayLike) -> None:
        """Start at rest at DH joints ``q0 (6,)``; clears a fault."""
        self.q = np.array(q0, float)
        self.servo.reset(self.robot.controller_from_dh(self.q))
        self.fault = None

    @property
    def stopped(self) -> bool:
        """True after a stop (the robot then holds its position)."""
        return self.fault is not None

    def step(self, T_base_flange: Array, t: float) -> Array:
        """Follow the flange target ``(4, 4)`` for one period; returns the DH joints ``q (6,)`` [rad] reached.

        ``t`` [s] is the time stamped on a fault raised in this period.
        """
        if self.fault is not None:
            return self.q.copy()
        try:
            q_t = nearest_ik(self.robot, T_base_flange, self.q)
        except UnreachableError:
            self.fault = Fault(float(t), "unreachable", None, math.nan)
            return self.q.copy()
        J_cmd = self.robot.controller_from_dh(q_t)
        J = self.servo.step(J_cmd)
        over = (J > self.upper) | (J < self.lower)
        if over.any():
            i = int(np.flatnonzero(over)[0])
            J = np.clip(J, self.lower, self.upper)
            self.servo.x = J.copy()
            self.servo.v[:] = 0.0
            self.fault = Fault(float(t), "joint_limit", i + 1, float(J[i]))
        elif abs(J[4]) <= self.wrist_zone:
            self.fault = Fault(float(t), "wrist_singularity", 5, float(J[4]))
        self.q = self.robot.dh_from_controller(J)
        return self.q.copy()
