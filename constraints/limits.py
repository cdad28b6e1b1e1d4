"""Joint and actuator limits of the cell as signed margins (thesis §4.3, Table 4-1).

- Serial robot: the controller-convention box :class:`kinematics.params.JointBox` (Table 4-1 positions;
  datasheet speeds and assumed accelerations, see ``kinematics/data/fanuc_m20ia.toml``). The box lives in
  the controller joints ``J = M q + c`` of the DH variables ``q``, so the position margins are linear in
  ``q``: ``J - lower`` and ``upper - J`` with gradient rows ``+-M``.
- Platform: the cranks ``|theta_i| <= theta_limit`` (0.9948 rad, §4.3.1) with ``theta = ik(pose)`` (closed
  form); gradient ``d theta / d pose`` by implicit differentiation of the leg closure (Eq. 3-8):
  ``x cos(phi) + z sin(phi) = p`` gives ``d theta_i / d d_i = (cos(phi) u_i + sin(phi) e_z - d_i / r_i) /
  (s_i sqrt(D_i))`` with ``d_i = T_i - A_i``; crank speed/acceleration limits are assumptions
  (``PlatformParams.velocity/acceleration``).
- Spindle: speed/acceleration limits of :class:`kinematics.cell.Spindle` (assumptions); its position is
  unlimited by default (continuous rotation stage), optionally a box.

Position margins are in [rad]; velocity margins in [rad/s] with gradients w.r.t. the 13 joint *rates*;
acceleration margins in [rad/s^2] with gradients w.r.t. the 13 joint *accelerations*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from kinematics.cell import N_JOINTS, Spindle
from kinematics.errors import InvalidInputError
from kinematics.params import JointBox
from kinematics.platform import PlatformParams, PlatformUnreachableError, Rss6Platform
from kinematics.transforms import as_array

from .margin import Array, Margin

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = ["JointLimits", "crank_angles_and_gradient"]

_EZ = np.array([0.0, 0.0, 1.0])


def crank_angles_and_gradient(platform: Rss6Platform, pose: Array) -> tuple[Array, Array, Array]:
    """Crank angles ``theta (6,)`` [rad], ``d theta / d pose (6, 6)`` and the discriminants ``D (6,)`` [m^2]
    of one platform pose ``(6,)`` (x, y, z [m], alpha, beta, gamma [rad]); the closed-form IK on
    ``params.branch`` (same formulas as :meth:`Rss6Platform.ik`). Raises
    :class:`kinematics.platform.PlatformUnreachableError` if a leg is out of reach."""
    P = platform.params
    x0, y0, z0, a, b, g = pose.tolist()
    ca_, sa, cb, sb, cg, sg = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(g), math.sin(g)
    R = np.array([[ca_ * cb, ca_ * sb * sg - sa * cg, ca_ * sb * cg + sa * sg],
                  [sa * cb, sa * sb * sg + ca_ * cg, sa * sb * cg - ca_ * sg],
                  [-sb, cb * sg, cb * cg]])
    Rt = P.T @ R.T                                   # R t_i, (6, 3)
    d = Rt + (np.array([x0, y0, z0]) - P.A)          # T_i - A_i
    U = P.crank_dir
    Wp = P.crank_perp                                # w_i: z for vertical crank planes
    x = d[:, 0] * U[:, 0] + d[:, 1] * U[:, 1]
    z = np.sum(d * Wp, axis=1)
    r = P.r
    p = ((d * d).sum(axis=1) + r * r - P.L * P.L) / (2.0 * r)
    D = x * x + z * z - p * p
    if D.min() < 0.0:
        legs = tuple(int(i) + 1 for i in np.flatnonzero(D < 0.0))
        raise PlatformUnreachableError(
            f"pose: leg(s) {list(legs)} out of reach (x^2 + z^2 - p^2 < 0)", legs=legs
        )
    sq = np.sqrt(D)
    s = P.branch
    S = p * z + s * x * sq
    C = p * x - s * z * sq
    n = x * x + z * z
    cphi, sphi = C / n, S / n
    if np.any(P.theta_offset != 0.0):
        co, so = np.cos(P.theta_offset), np.sin(P.theta_offset)
        theta = np.arctan2(S * co - C * so, C * co + S * so)
    else:
        theta = np.arctan2(S, C)
    W = (cphi[:, None] * U - d / r[:, None]) / (s * sq)[:, None]
    W += (sphi / (s * sq))[:, None] * Wp
    G = np.empty((6, 6))
    G[:, :3] = W
    M = np.empty((6, 3))  # (R t_i) x w_i
    M[:, 0] = Rt[:, 1] * W[:, 2] - Rt[:, 2] * W[:, 1]
    M[:, 1] = Rt[:, 2] * W[:, 0] - Rt[:, 0] * W[:, 2]
    M[:, 2] = Rt[:, 0] * W[:, 1] - Rt[:, 1] * W[:, 0]
    E = np.array([[0.0, -sa, ca_ * cb], [0.0, ca_, sa * cb], [1.0, 0.0, -sb]])
    G[:, 3:] = M @ E
    return theta, G, D


def _names(prefix: str, n: int) -> tuple[str, ...]:
    return tuple(f"{prefix}{i + 1}_{side}" for i in range(n) for side in ("lower", "upper"))


def _interleave(lo: Array, hi: Array) -> Array:
    out = np.empty(2 * len(lo))
    out[0::2], out[1::2] = lo, hi
    return out


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Limits of the 13 cell joints, built on the machines' own parameter objects (no copies of numbers).

    Attributes:
        serial: controller-convention box of the serial robot (``J = M q + c``).
        platform: the 6-RSS platform (``params.theta_limit`` [rad], ``params.velocity`` [rad/s],
            ``params.acceleration`` [rad/s^2]).
        spindle: speed/acceleration limits of the rotary stage.
        spindle_position: ``(lower, upper)`` [rad]; ``(-inf, inf)`` = continuous rotation (no rows).
    """

    serial: JointBox
    platform: Rss6Platform
    spindle: Spindle
    spindle_position: tuple[float, float] = (-math.inf, math.inf)
    _serial_grad: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.spindle_position)
        if not lo < hi:
            raise InvalidInputError(
                f"JointLimits.spindle_position: need lower < upper, got {self.spindle_position}"
            )
        object.__setattr__(self, "spindle_position", (lo, hi))
        G = np.zeros((12, N_JOINTS))
        G[0::2, :6] = self.serial.M
        G[1::2, :6] = -self.serial.M
        G.setflags(write=False)
        object.__setattr__(self, "_serial_grad", G)

    @classmethod
    def from_cell(cls, cell: Cell, spindle_position: tuple[float, float] | None = None) -> JointLimits:
        """The limits of ``cell`` (robot box, platform actuator range, spindle)."""
        return cls(
            cell.robot.limits,
            cell.platform,
            cell.spindle,
            (-math.inf, math.inf) if spindle_position is None else spindle_position,
        )

    @property
    def params(self) -> PlatformParams:
        """The platform's parameters (crank range and rate limits)."""
        return self.platform.params

    @property
    def has_spindle_position(self) -> bool:
        """True if the spindle angle is boxed (two more position rows)."""
        return math.isfinite(self.spindle_position[0]) or math.isfinite(self.spindle_position[1])

    @property
    def position_names(self) -> tuple[str, ...]:
        """Row names of :meth:`position_margins`: ``J1_lower, J1_upper, ..., crank6_upper[, spindle_*]``."""
        extra = ("spindle_lower", "spindle_upper") if self.has_spindle_position else ()
        return _names("J", 6) + _names("crank", 6) + extra

    # ------------------------------------------------------------------ positions
    def serial_margins(self, q: ArrayLike) -> Margin:
        """12 margins [rad] ``J_i - lower_i, upper_i - J_i`` of DH joints ``q (6,)`` (controller
        convention)."""
        q = as_array(q, "q", (6,))
        if q.shape != (6,):
            raise InvalidInputError(f"q: expected shape (6,), got {q.shape}")
        J = self.serial.M @ q + self.serial.c
        return Margin(
            _interleave(J - self.serial.lower, self.serial.upper - J),
            self._serial_grad.copy(),
            _names("J", 6),
        )

    def crank_margins(self, pose: ArrayLike) -> Margin:
        """12 margins [rad] ``theta_i + limit, limit - theta_i`` of a platform pose ``(6,)``; raises
        :class:`kinematics.platform.PlatformUnreachableError` if a leg is out of reach."""
        pose = as_array(pose, "pose", (6,))
        if pose.shape != (6,):
            raise InvalidInputError(f"pose: expected shape (6,), got {pose.shape}")
        th, G, _ = crank_angles_and_gradient(self.platform, pose)
        lim = self.params.theta_limit
        grad = np.zeros((12, N_JOINTS))
        grad[0::2, 6:12] = G
        grad[1::2, 6:12] = -G
        return Margin(_interleave(th + lim, lim - th), grad, _names("crank", 6))

    def spindle_margins(self, phi: float) -> Margin:
        """``phi - lower, upper - phi`` [rad] if the spindle is boxed, else no rows."""
        if not self.has_spindle_position:
            return Margin(np.zeros(0), np.zeros((0, N_JOINTS)), ())
        phi = float(as_array(phi, "phi", ()))
        lo, hi = self.spindle_position
        grad = np.zeros((2, N_JOINTS))
        grad[0, 12], grad[1, 12] = 1.0, -1.0
        return Margin(np.array([phi - lo, hi - phi]), grad, ("spindle_lower", "spindle_upper"))

    def position_margins(self, x: ArrayLike) -> Margin:
        """All position margins [rad] of the 13 cell joints ``x (13,)``, rows :attr:`position_names`."""
        x = _check_x(x, "x")
        s = self.serial_margins(x[:6])
        c = self.crank_margins(x[6:12])
        sp = self.spindle_margins(x[12])
        return Margin(
            np.concatenate([s.value, c.value, sp.value]),
            np.concatenate([s.gradient, c.gradient, sp.gradient]),
            s.names + c.names + sp.names,
        )

    def position_values(self, X: ArrayLike) -> Array:
        """Position margin values ``(M, m)`` [rad] of many configurations ``X (M, 13)`` (no gradients), for
        checking plans; rows as :attr:`position_names`. Unreachable platform poses raise."""
        X = as_array(X, "X", (N_JOINTS,)).reshape(-1, N_JOINTS)
        J = X[:, :6] @ self.serial.M.T + self.serial.c
        th = self.platform.ik(X[:, 6:12])
        lim = self.params.theta_limit
        cols = [
            np.stack([J - self.serial.lower, self.serial.upper - J], axis=-1).reshape(len(X), 12),
            np.stack([th + lim, lim - th], axis=-1).reshape(len(X), 12),
        ]
        if self.has_spindle_position:
            lo, hi = self.spindle_position
            cols.append(np.stack([X[:, 12] - lo, hi - X[:, 12]], axis=-1))
        return np.concatenate(cols, axis=1)

    # ------------------------------------------------------------------ rates
    def velocity_margins(self, x: ArrayLike, xdot: ArrayLike) -> Margin:
        """Speed margins [rad/s] of the controller joints (``M qdot``), the cranks (``theta_dot = d theta /
        d pose · pose_dot``) and the spindle, at ``x (13,)`` with rates ``xdot (13,)``.

        Rows ``Jv1_lower, Jv1_upper, ..., cranky6_upper, spindlev_lower, spindlev_upper`` (``rate + limit``,
        ``limit - rate``); gradient w.r.t. the 13 joint rates ``xdot``.
        """
        x = _check_x(x, "x")
        xdot = _check_x(xdot, "xdot")
        _, G, _ = crank_angles_and_gradient(self.platform, x[6:12])
        return self._rate_margins(
            self.serial.M @ xdot[:6],
            G @ xdot[6:12],
            float(xdot[12]),
            G,
            self.serial.velocity,
            self.params.velocity,
            self.spindle.velocity,
            "v",
        )

    def acceleration_margins(self, x: ArrayLike, xddot: ArrayLike, xdot: ArrayLike | None = None) -> Margin:
        """Acceleration margins [rad/s^2] like :meth:`velocity_margins` (rows ``Ja*``, ``cranka*``,
        ``spindlea*``), gradient w.r.t. the 13 joint accelerations ``xddot``.

        Crank accelerations are ``theta_ddot = G pose_ddot + (dG/dt) pose_dot`` with ``G = d theta / d pose``;
        the second term (needs ``xdot``; omitted if ``None``) by a central difference of ``G`` along
        ``pose_dot``.
        """
        x = _check_x(x, "x")
        xddot = _check_x(xddot, "xddot")
        _, G, _ = crank_angles_and_gradient(self.platform, x[6:12])
        th_dd = G @ xddot[6:12]
        if xdot is not None:
            pd = _check_x(xdot, "xdot")[6:12]
            nrm = float(np.linalg.norm(pd))
            if nrm > 0.0:
                h = 1e-6 / nrm
                _, Gp, _ = crank_angles_and_gradient(self.platform, x[6:12] + h * pd)
                _, Gm, _ = crank_angles_and_gradient(self.platform, x[6:12] - h * pd)
                th_dd = th_dd + (Gp - Gm) @ pd / (2.0 * h)
        return self._rate_margins(
            self.serial.M @ xddot[:6],
            th_dd,
            float(xddot[12]),
            G,
            self.serial.acceleration,
            self.params.acceleration,
            self.spindle.acceleration,
            "a",
        )

    def _rate_margins(
        self,
        Jr: Array,
        thr: Array,
        phir: float,
        G: Array,
        serial_lim: Array,
        crank_lim: float,
        spindle_lim: float,
        tag: str,
    ) -> Margin:
        value = np.concatenate(
            [
                _interleave(Jr + serial_lim, serial_lim - Jr),
                _interleave(thr + crank_lim, crank_lim - thr),
                [phir + spindle_lim, spindle_lim - phir],
            ]
        )
        grad = np.zeros((26, N_JOINTS))
        grad[0:12:2, :6] = self.serial.M
        grad[1:12:2, :6] = -self.serial.M
        grad[12:24:2, 6:12] = G
        grad[13:24:2, 6:12] = -G
        grad[24, 12], grad[25, 12] = 1.0, -1.0
        names = (
            _names(f"J{tag}", 6) + _names(f"crank{tag}", 6) + (f"spindle{tag}_lower", f"spindle{tag}_upper")
        )
        return Margin(value, grad, names)

    # ------------------------------------------------------------------ CasADi twins (offline NLP)
    def serial_margins_sx(self, q: ca.SX) -> ca.SX:
        """SX ``(12, 1)`` twin of :meth:`serial_margins` (``q`` a 6x1 SX)."""
        J = ca.mtimes(ca.DM(self.serial.M), q) + ca.DM(self.serial.c)
        lo, hi = ca.DM(self.serial.lower), ca.DM(self.serial.upper)
        return ca.vec(ca.horzcat(J - lo, hi - J).T)

    def crank_margins_sx(self, pose: ca.SX) -> ca.SX:
        """SX ``(12, 1)`` twin of :meth:`crank_margins` via
        :func:`kinematics.platform_casadi.platform_ik_expressions`."""
        from kinematics.platform_casadi import platform_ik_expressions

        theta, _ = platform_ik_expressions(self.params, pose)
        lim = self.params.theta_limit
        return ca.vec(ca.horzcat(theta + lim, lim - theta).T)

    def position_margins_sx(self, x: ca.SX) -> ca.SX:
        """SX ``(m, 1)`` twin of :meth:`position_margins` for a 13x1 SX ``x``."""
        parts = [self.serial_margins_sx(x[0:6]), self.crank_margins_sx(x[6:12])]
        if self.has_spindle_position:
            lo, hi = self.spindle_position
            parts.append(ca.vertcat(x[12] - lo, hi - x[12]))
        return ca.vertcat(*parts)


def _check_x(x: ArrayLike, name: str) -> Array:
    x = as_array(x, name, (N_JOINTS,))
    if x.shape != (N_JOINTS,):
        raise InvalidInputError(f"{name}: expected the 13 cell joints, shape (13,), got {x.shape}")
    return x
