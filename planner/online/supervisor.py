"""The safety supervisor: the last stage of every corrector cycle; nothing leaves the corrector unchecked.

Each cycle the candidate pair (platform pose, serial flange target) is checked on what would actually be
commanded, not on a model's prediction:

- platform: every leg reachable, every crank inside ``±(theta_limit - crank_margin)``, every leg's tangency
  ``sqrt(D_i) / L_i >= min_tangency``, and the crank change from the last commanded cranks within
  ``velocity · dt · cycles`` (``cycles`` = cycles since that command, 1 normally);
- serial: the nearest-branch IK of the flange target (from the last commanded joints, no limits applied —
  the branch the controller will take), every controller joint inside its limits by ``joint_margin``, the
  per-cycle joint change within ``velocity · dt · cycles``, and ``|J5| >= wrist_margin`` (outside the
  Fanuc's wrist zone).

The margins are :data:`constraints.safe_set.SUPERVISOR`. A failing pair is never commanded: the corrector
holds the last safe pair and reports the failed check by name (:attr:`Check`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from constraints.cell_margins import CellMargins
from constraints.safe_set import SUPERVISOR, SafeSet
from kinematics.errors import UnreachableError

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

Array = np.ndarray

__all__ = ["SafetySupervisor"]

_TOL = 1e-9


class SafetySupervisor:
    """Checks candidate commands against the hard safe set (see the module docstring).

    Args:
        cell: the :class:`kinematics.cell.Cell`.
        dt: the control cycle [s].
        safe: the margins (default :data:`constraints.safe_set.SUPERVISOR`).

    Attributes:
        q, J: ``(6,)`` last commanded serial joints, DH and controller [rad].
        theta: ``(6,)`` last commanded cranks [rad]; pose: ``(6,)`` the platform pose commanded with them.
        holds: ``{check name: cycles held}`` since :meth:`reset`.
    """

    CHECKS = ("platform_unreachable", "crank_range", "crank_rate", "tangency", "serial_unreachable",
              "joint_limit", "joint_rate", "wrist", "nonfinite")

    def __init__(self, cell: Cell, dt: float, safe: SafeSet = SUPERVISOR):
        self.cell, self.robot, self.platform = cell, cell.robot, cell.platform
        self.safe = safe
        self.dt = float(dt)
        lim = self.robot.limits
        self._lo = (lim.lower + safe.joint_margin).tolist()
        self._hi = (lim.upper - safe.joint_margin).tolist()
        self._jrate = (lim.velocity * self.dt * safe.rate_fraction).tolist()
        P = self.platform.params
        self._theta_lim = float(P.theta_limit - safe.crank_margin)
        self._crate = float(P.velocity * self.dt * safe.rate_fraction)
        self._wrist = float(safe.wrist_margin)
        # crank and tangency rows in one compiled call (constraints.cell_margins); serial rows are checked
        # here
        self._margins = CellMargins(cell, min_tangency=safe.min_tangency)
        names = self._margins.names
        self._ic = names.index("crank1_lower")
        self._it = names.index("leg1_tangency")
        self._x = np.zeros(13)
        self._MT = np.asarray(lim.M, float)
        self._c = np.asarray(lim.c, float)
        self.q = np.zeros(6)
        self.J = np.zeros(6)
        self.theta = np.zeros(6)
        self.pose = np.zeros(6)
        self.holds = {c: 0 for c in self.CHECKS}

    def reset(self, q: Array, pose: Array) -> None:
        """The last commanded pair is DH joints ``q (6,)`` and platform ``pose (6,)``; counters zeroed."""
        self.q[:] = q
        self.J[:] = self._MT @ self.q + self._c
        self.pose[:] = pose
        self.theta[:] = self.platform.ik(self.pose)
        self.holds = {c: 0 for c in self.CHECKS}

    # ------------------------------------------------------------------ checks
    def check_platform(self, pose: Array, cycles: int = 1) -> tuple[str, Array | None]:
        """``("", theta)`` if the platform ``pose (6,)`` passes, else ``(failed check, None)``."""
        pl = pose.tolist()
        if not math.isfinite(sum(pl)):
            return "nonfinite", None
        x = self._x
        x[6:12] = pose
        try:
            mg = self._margins.evaluate(x)
        except UnreachableError:
            return "platform_unreachable", None
        v = mg.value
        lim = self.platform.params.theta_limit
        # crank_i_lower = theta_i + lim
        th = v[self._ic:self._ic + 12:2] - lim
        tl = th.tolist()
        if max(abs(t) for t in tl) > self._theta_lim + _TOL:
            return "crank_range", None
        if float(v[self._it:self._it + 6].min()) < -_TOL:                        # leg tangency - min_tangency
            return "tangency", None
        step = self._crate * max(int(cycles), 1) + _TOL
        if max(abs(a - b) for a, b in zip(tl, self.theta.tolist())) > step:
            return "crank_rate", None
        return "", th

    def check_serial(self, T_robot_flange: Array, cycles: int = 1) -> tuple[str, Array | None]:
        """``("", q)`` if the flange target ``(4, 4)`` (robot base, [m]) passes, else ``(failed, None)``."""
        if not math.isfinite(float(T_robot_flange.sum())):
            return "nonfinite", None
        try:
            q = self.robot.ik_nearest(T_robot_flange, self.q)
        except UnreachableError:
            return "serial_unreachable", None
        except Exception:                   # noqa: BLE001 - e.g. a non-rigid target: never commanded
            return "serial_unreachable", None
        J = (self._MT @ q + self._c).tolist()
        lo, hi = self._lo, self._hi
        for i in range(6):
            if not lo[i] - _TOL <= J[i] <= hi[i] + _TOL:
                return "joint_limit", None
        if abs(J[4]) < self._wrist - _TOL:
            return "wrist", None
        n = max(int(cycles), 1)
        Jl = self.J.tolist()
        for i in range(6):
            if abs(J[i] - Jl[i]) > self._jrate[i] * n + _TOL:
                return "joint_rate", None
        return "", q

    def accept(self, q: Array, pose: Array, theta: Array) -> None:
        """Record the pair just commanded (DH ``q``, platform ``pose``, its cranks ``theta``)."""
        self.q[:] = q
        self.J[:] = self._MT @ self.q + self._c
        self.pose[:] = pose
        self.theta[:] = theta

    def accept_platform(self, pose: Array, theta: Array) -> None:
        """Record a platform command alone (the serial target held)."""
        self.pose[:] = pose
        self.theta[:] = theta

    def count(self, check: str) -> None:
        """Count one cycle held by ``check``."""
        self.holds[check] = self.holds.get(check, 0) + 1
