"""CasADi (SX) twins of the serial robot's forward kinematics and of the cell's roller pose.

Built from the same parameter objects as the numeric model; tests hold them equal to ≤ 1e-12.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from .params import SerialParams

if TYPE_CHECKING:  # pragma: no cover
    from .cell import Cell

__all__ = ["dh_link_sx", "serial_fk_sx", "serial_fk_function", "pose_T_sx", "roller_in_mandrel_sx",
           "roller_in_mandrel_function", "rot_log_sx"]


def dh_link_sx(alpha: float, a: float, d: float, theta: ca.SX) -> ca.SX:
    """Modified DH link transform ``Rx(alpha) Tx(a) Rz(theta) Tz(d)`` (4x4 SX)."""
    ct, st = ca.cos(theta), ca.sin(theta)
    cal, sal = float(np.cos(alpha)), float(np.sin(alpha))
    if abs(cal) < 1e-15:
        cal = 0.0
    if abs(sal) < 1e-15:
        sal = 0.0
    return ca.vertcat(
        ca.horzcat(ct, -st, 0, a),
        ca.horzcat(st * cal, ct * cal, -sal, -sal * d),
        ca.horzcat(st * sal, ct * sal, cal, cal * d),
        ca.horzcat(0, 0, 0, 1),
    )


def serial_fk_sx(p: SerialParams, q: ca.SX) -> ca.SX:
    """``T_base_flange`` (4x4 SX) of DH joint variables ``q`` (6x1 SX)."""
    T: ca.SX = ca.SX(ca.DM(p.T_base_0))
    for i in range(6):
        T = ca.mtimes(T, dh_link_sx(p.alpha[i], p.a[i], p.d[i], q[i] + p.theta_offset[i]))
    return ca.mtimes(T, ca.DM(p.T_6_flange))


def serial_fk_function(p: SerialParams) -> ca.Function:
    """CasADi Function ``fk(q[6]) -> T[4x4]``."""
    q = ca.SX.sym("q", 6)
    return ca.Function("serial_fk", [q], [serial_fk_sx(p, q)], ["q"], ["T"])


def pose_T_sx(pose: ca.SX) -> ca.SX:
    """4x4 SX transform of a pose vector (x, y, z, α, β, γ), R = Rz(α)Ry(β)Rx(γ) (Eq. 5-3)."""
    a, b, g = pose[3], pose[4], pose[5]
    ca_, sa, cb, sb, cg, sg = ca.cos(a), ca.sin(a), ca.cos(b), ca.sin(b), ca.cos(g), ca.sin(g)
    Rz = ca.vertcat(ca.horzcat(ca_, -sa, 0), ca.horzcat(sa, ca_, 0), ca.horzcat(0, 0, 1))
    Ry = ca.vertcat(ca.horzcat(cb, 0, sb), ca.horzcat(0, 1, 0), ca.horzcat(-sb, 0, cb))
    Rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cg, -sg), ca.horzcat(0, sg, cg))
    R = ca.mtimes([Rz, Ry, Rx])
    return ca.vertcat(ca.horzcat(R, pose[:3]), ca.horzcat(0, 0, 0, 1))


def _inv_sx(T: ca.SX) -> ca.SX:
    R, p = T[:3, :3], T[:3, 3]
    return ca.vertcat(ca.horzcat(R.T, -ca.mtimes(R.T, p)), ca.horzcat(0, 0, 0, 1))


def roller_in_mandrel_sx(cell: Cell, q: ca.SX, pose: ca.SX, phi: ca.SX) -> ca.SX:
    """``T_mandrel_roller`` (4x4 SX) of the 13 cell joints; twin of :meth:`Cell.roller_in_mandrel`."""
    c, s = ca.cos(phi), ca.sin(phi)
    Rz = ca.vertcat(ca.horzcat(c, -s, 0, 0), ca.horzcat(s, c, 0, 0), ca.horzcat(0, 0, 1, 0),
                    ca.horzcat(0, 0, 0, 1))
    T_pm = ca.mtimes([pose_T_sx(pose), Rz, ca.DM(cell.T_top_mandrel)])
    T_pr = ca.DM(cell._T_platform_robot)
    T_rr = ca.mtimes(serial_fk_sx(cell.robot.params, q), ca.DM(cell.T_flange_roller))
    return ca.mtimes([_inv_sx(T_pm), T_pr, T_rr])


def roller_in_mandrel_function(cell: Cell) -> ca.Function:
    """CasADi Function ``roller_in_mandrel(q[6], pose[6], phi) -> T[4x4]``."""
    q, pose, phi = ca.SX.sym("q", 6), ca.SX.sym("pose", 6), ca.SX.sym("phi")
    return ca.Function("roller_in_mandrel", [q, pose, phi], [roller_in_mandrel_sx(cell, q, pose, phi)],
                       ["q", "pose", "phi"], ["T"])


def rot_log_sx(R: ca.SX) -> ca.SX:
    """Small-angle-safe rotation residual (3x1 SX): vee of (R − Rᵀ)/2, equal to sin(θ)·axis.

    Zero exactly when R = I (for θ < π); used as the rotation equality residual inside the NLP, where the
    residual is driven to 0 and its Jacobian at 0 equals that of log(R).
    """
    return 0.5 * ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
