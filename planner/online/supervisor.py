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
_SERIAL_CHECKS = ("", "serial_unreachable", "", "joint_limit", "wrist", "joint_rate")


def _serial_kernel(T, kc, near, qs, cost, q, sc, J_last, n, J):  # noqa: ANN001, ANN202 - numba types it
    """:meth:`SafetySupervisor.check_serial` in one compiled call: the nearest-branch IK of ``T (4, 4)``
    from ``near (6,)`` into ``q (6,)`` (the compiled ``SerialRobot.ik_nearest``), ``J (6,) = M q + c``, and
    the checks; ``sc = [M (36, row-major), c, lo, hi, rate (6 each), wrist, tol]``. Returns an index of
    ``_SERIAL_CHECKS``: 0 passed, 1 out of reach, 2 ``T`` not rigid or not finite (the caller decides), 3-5
    the failed check."""
    st = _IK(T, kc, near, qs, cost, q)
    if st:
        return st
    tol = sc[61]
    for i in range(6):
        s = sc[6 * i] * q[0]
        for k in range(1, 6):
            s += sc[6 * i + k] * q[k]
        J[i] = s + sc[36 + i]
    for i in range(6):
        if not sc[42 + i] - tol <= J[i] <= sc[48 + i] + tol:
            return 3
    if abs(J[4]) < sc[60] - tol:
        return 4
    for i in range(6):
        if abs(J[i] - J_last[i]) > sc[54 + i] * n + tol:
            return 5
    return 0


_SERIAL_COMPILED = None


def _serial_fast():  # noqa: ANN202
    """The compiled :func:`_serial_kernel` (once per process, cached on disk), or ``None`` without numba."""
    global _SERIAL_COMPILED, _IK
    if _SERIAL_COMPILED is None:
        from kinematics.serial import _ik_fast

        ik = _ik_fast()
        if ik is None:
            return None
        import numba

        _IK = ik                               # the kernel's call resolves to the compiled IK
        _SERIAL_COMPILED = numba.njit(cache=True, fastmath=False)(_serial_kernel)
    return _SERIAL_COMPILED


_IK = None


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

    _st: Array
    q: Array
    J: Array
    pose: Array
    theta: Array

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
        self._fast = self._margins.backend == "numba"
        self._val = np.zeros(self._margins.size)
        self._grad = self._margins.gradient_template()
        self._MT = np.asarray(lim.M, float)
        self._c = np.asarray(lim.c, float)
        # the compiled check_serial (IK + checks in one call; compiled on first use)
        self._sc = np.r_[self._MT.ravel(), self._c, self._lo, self._hi, self._jrate, self._wrist, _TOL]
        self._serial_fn: object = None
        self._ik_args: tuple[Array, Array, Array] | None = None
        self._q_out = np.zeros(6)
        self._J_out = np.zeros(6)
        # the last commanded pair: rows of one buffer (the corrector's compiled cycle writes them)
        self.use_buffer(np.zeros((4, 6)))
        self.holds = {c: 0 for c in self.CHECKS}

    def use_buffer(self, st: Array) -> None:
        """Keep the last commanded pair in ``st (4, 6)`` (rows q, J, pose, theta; its current values copied
        in): the corrector's compiled cycle gives it a view of its one buffer."""
        if getattr(self, "_st", None) is not None:
            st[:] = self._st
        self._st = st
        self.q, self.J, self.pose, self.theta = st[0], st[1], st[2], st[3]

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
        failed, tl = self._platform_static(pose)
        return self._platform_rate(failed, tl, cycles)

    def plan_platform(self, poses: Array) -> None:
        """Precompute the pose-only checks of :meth:`check_platform` (reach, crank range, tangency) at every
        pose of ``poses (N, 6)`` (the plan's), for :meth:`check_platform_plan`."""
        self._plan_static = [self._platform_static(p) for p in np.asarray(poses, float)]

    def check_platform_plan(self, k: int, cycles: int = 1) -> tuple[str, Array | None]:
        """:meth:`check_platform` of ``poses[k]`` of :meth:`plan_platform` (the same result; only the crank
        rate is checked now)."""
        failed, tl = self._plan_static[k]
        return self._platform_rate(failed, tl, cycles)

    def _platform_rate(self, failed: str, tl: list[float] | None, cycles: int) -> tuple[str, Array | None]:
        if failed or tl is None:
            return failed, None
        step = self._crate * max(int(cycles), 1) + _TOL
        if max(abs(a - b) for a, b in zip(tl, self.theta.tolist())) > step:
            return "crank_rate", None
        return "", np.array(tl)

    def _platform_static(self, pose: Array) -> tuple[str, list[float] | None]:
        """``("", cranks)`` or ``(failed check, None)``: the checks of ``pose (6,)`` that depend on it
        alone."""
        pl = pose.tolist()
        if not math.isfinite(sum(pl)):
            return "nonfinite", None
        x = self._x
        x[6:12] = pose
        lim = self.platform.params.theta_limit
        if self._fast:                        # the same kernel, into preallocated buffers
            if self._margins.evaluate_into(x, self._val, self._grad):
                return "platform_unreachable", None
            v = self._val.tolist()
        else:
            try:
                v = self._margins.evaluate(x).value.tolist()
            except UnreachableError:
                return "platform_unreachable", None
        # crank_i_lower = theta_i + lim
        ic, it = self._ic, self._it
        tl = [v[ic + 2 * i] - lim for i in range(6)]
        if max(abs(t) for t in tl) > self._theta_lim + _TOL:
            return "crank_range", None
        if min(v[it:it + 6]) < -_TOL:                                      # leg tangency - min_tangency
            return "tangency", None
        return "", tl

    def check_serial(self, T_robot_flange: Array, cycles: int = 1) -> tuple[str, Array | None]:
        """``("", q)`` if the flange target ``(4, 4)`` (robot base, [m]) passes, else ``(failed, None)``.

        A float64 ``(4, 4)`` array goes through one compiled call (IK and checks, numba; the same checks as
        :meth:`check_serial_reference`, tested equal; ``q`` equal up to the last bits of ``math.hypot``)."""
        fn = self._serial_fn
        if fn is None:
            self.serial_kernel_args()
            fn = self._serial_fn
        if fn and type(T_robot_flange) is np.ndarray and T_robot_flange.shape == (4, 4) \
                and T_robot_flange.dtype == np.float64:
            assert self._ik_args is not None
            kc, qs, cost = self._ik_args
            code = fn(T_robot_flange, kc, self.q, qs, cost, self._q_out,  # type: ignore[operator]
                      self._sc, self.J, max(int(cycles), 1), self._J_out)
            if code != 2:
                return (_SERIAL_CHECKS[code], None) if code else ("", self._q_out.copy())
        return self.check_serial_reference(T_robot_flange, cycles)

    def serial_kernel_args(self) -> tuple[Array, Array, Array] | None:
        """The compiled serial check's IK arguments ``(constants, scratch, scratch)`` (set up once), or
        ``None`` without the compiled path."""
        if self._serial_fn is None:
            args = self.robot.ik_kernel_args()
            self._serial_fn = (_serial_fast() if args is not None else None) or False
            self._ik_args = args
        return self._ik_args if self._serial_fn else None

    def accept_joints(self, q: Array) -> None:
        """The controller joints of the last commanded DH joints :attr:`q` (as :meth:`accept`)."""
        np.add(np.matmul(self._MT, self.q, out=self._J_out), self._c, out=self.J)

    def check_serial_reference(self, T_robot_flange: Array, cycles: int = 1) -> tuple[str, Array | None]:
        """:meth:`check_serial` in Python (``SerialRobot.ik_nearest`` and list arithmetic): the oracle of
        its compiled path, and its path for non-finite or non-rigid targets."""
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
