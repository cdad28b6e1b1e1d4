"""Scalar twins of the pose helpers: ``math`` versions of a few :mod:`kinematics.transforms` functions for
the 8 ms loop, with preallocated outputs.

Same formulas and conventions (tested equal to the batched versions in ``tests/test_online_fast.py``); they
exist only because numpy's per-call overhead dominates for single 3x3/4x4 objects.

:class:`ArmFactors` is the scalar twin of :mod:`constraints.singularity`'s elbow angle
(``elbow_trigger(mode="exact")``) and shoulder factor with its gradient (``singularity_factors``,
``factor_gradients``), for the online step (tested equal on random ``q`` in ``tests/test_online_fast.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from kinematics.transforms import so3_exp_one

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.serial import SerialRobot

Array = np.ndarray

__all__ = ["ArmFactors", "PoseAlgebra", "T_from_pose_into", "all_finite", "euler_zyx", "pose_error_into",
           "pose_from_T_into",
           "rot_exp_into", "rot_log"]


def all_finite(a: Array) -> bool:
    """True if every element of the small 1-D array ``a`` is finite (no NaN/inf): the sum of finite
    floats is finite unless it overflows, which the element check then settles."""
    lst = a.tolist()
    if math.isfinite(sum(lst)):
        return True
    return all(math.isfinite(v) for v in lst)


def rot_exp_into(w0: float, w1: float, w2: float, out: Array) -> Array:
    """Rodrigues: the rotation of the rotation vector (w0, w1, w2) [rad] into ``out (3, 3)``."""
    return so3_exp_one(w0, w1, w2, out)


def T_from_pose_into(pose: Array, out: Array) -> Array:
    """Pose vector ``(6,)`` -> ``out (4, 4)`` (R = Rz(a) Ry(b) Rx(g), Eq. 5-3); returns ``out``."""
    x, y, z, a, b, g = pose.tolist()
    ca, sa, cb, sb, cg, sg = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(g), math.sin(g)
    out[0, 0] = ca * cb
    out[0, 1] = ca * sb * sg - sa * cg
    out[0, 2] = ca * sb * cg + sa * sg
    out[1, 0] = sa * cb
    out[1, 1] = sa * sb * sg + ca * cg
    out[1, 2] = sa * sb * cg - ca * sg
    out[2, 0] = -sb
    out[2, 1] = cb * sg
    out[2, 2] = cb * cg
    out[0, 3] = x
    out[1, 3] = y
    out[2, 3] = z
    out[3, 0] = out[3, 1] = out[3, 2] = 0.0
    out[3, 3] = 1.0
    return out


def euler_zyx(R: Array) -> tuple[float, float, float]:
    """(alpha, beta, gamma) of ``R (3, 3)`` (away from gimbal lock; as :func:`euler_zyx_from_matrix`)."""
    r = R.tolist()
    sb = max(-1.0, min(1.0, -r[2][0]))
    cb = math.hypot(r[2][1], r[2][2])
    return math.atan2(r[1][0], r[0][0]), math.atan2(sb, cb), math.atan2(r[2][1], r[2][2])


def rot_log(R: Array) -> tuple[float, float, float]:
    """Rotation vector of ``R (3, 3)`` [rad] (angle < pi - 1e-3; as :func:`so3_log` there)."""
    r = R.tolist()
    v0, v1, v2 = r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]
    s = 0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    c = max(-1.0, min(1.0, 0.5 * (r[0][0] + r[1][1] + r[2][2] - 1.0)))
    th = math.atan2(s, c)
    f = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * math.sin(th))
    return f * v0, f * v1, f * v2


def pose_error_into(T: Array, T_target: Array, out: Array) -> Array:
    """``out (6,)`` = ``[p_target - p; log(R_target R^T)]`` (:func:`kinematics.transforms.pose_error`)."""
    a, b = T_target.tolist(), T.tolist()
    out[0], out[1], out[2] = a[0][3] - b[0][3], a[1][3] - b[1][3], a[2][3] - b[2][3]
    out[3], out[4], out[5] = rot_log(T_target[:3, :3] @ T[:3, :3].T)
    return out


@dataclass(frozen=True)
class ArmFactors:
    """Scalar twins of :mod:`constraints.singularity` (same geometry, same formulas) at one DH ``q (6,)``.

    With ``θi' = qi + θ_offset_i`` and ``w = -sin(α3) d4`` (the constraints' notation):
    elbow factor ``a3 sin θ3' + w cos θ3' = hypot(a3, w) sin(θ3' + atan2(w, a3))`` [m]; the elbow *angle*
    is ``θ3' + phase``, ``phase = θ_offset_3 + atan2(w, a3)`` [rad] (its folded value is
    ``elbow_trigger(robot, q, mode="exact").value``). Shoulder factor ``a1 + cos θ2' u - sin θ2' v`` [m]
    (signed distance of the wrist centre from axis 1), ``u = a2 + a3 cos θ3' - w sin θ3'``, ``v`` = elbow.

    Attributes:
        a1, a2, a3, w: [m]; off2, off3: θ_offset_2, θ_offset_3 [rad]; phase: elbow phase [rad].
    """

    a1: float
    a2: float
    a3: float
    w: float
    off2: float
    off3: float
    phase: float

    @classmethod
    def from_robot(cls, robot: SerialRobot) -> ArmFactors:
        """The constants of ``robot`` (a :class:`kinematics.serial.SerialRobot`)."""
        p = robot.params
        a3, w = float(p.a[3]), float(-math.sin(p.alpha[3]) * p.d[3])
        off3 = float(p.theta_offset[2])
        return cls(float(p.a[1]), float(p.a[2]), a3, w, float(p.theta_offset[1]), off3,
                   off3 + math.atan2(w, a3))

    def elbow_distance(self, q3: float) -> float:
        """Angular distance [rad] of the elbow angle ``q3 + phase`` from {0, π} (= ``|elbow_trigger(mode=
        "exact").value|``; ``|elbow| = hypot(a3, w) · sin(distance)`` [m])."""
        a = abs(math.remainder(q3 + self.phase, 2.0 * math.pi))
        return min(a, math.pi - a)

    def shoulder_into(self, q2: float, q3: float, grad: Array) -> float:
        """``|shoulder|`` [m] (distance of the wrist centre from axis 1); writes its gradient
        ``d|shoulder|/dq``
        into ``grad (6,)`` (``sign(shoulder) · factor_gradients(robot, q)[1]``, + at 0)."""
        t2, t3 = q2 + self.off2, q3 + self.off3
        c2, s2, c3, s3 = math.cos(t2), math.sin(t2), math.cos(t3), math.sin(t3)
        a3, w = self.a3, self.w
        dv3 = a3 * c3 - w * s3
        u = self.a2 + dv3
        v = a3 * s3 + w * c3
        sh = self.a1 + c2 * u - s2 * v
        sg = 1.0 if sh >= 0.0 else -1.0
        grad[0] = grad[3] = grad[4] = grad[5] = 0.0
        grad[1] = sg * (-s2 * u - c2 * v)
        grad[2] = sg * (-c2 * v - s2 * dv3)
        return sg * sh


def pose_from_T_into(T: Array, out: Array) -> Array:
    """``out (6,)`` = the pose vector (x, y, z, alpha, beta, gamma) of ``T (4, 4)`` (:func:`pose_from_T`)."""
    out[0], out[1], out[2] = T[0, 3], T[1, 3], T[2, 3]
    out[3], out[4], out[5] = euler_zyx(T[:3, :3])
    return out


class PoseAlgebra:
    """Relative platform poses on pose vectors (Eq. 5-3), with preallocated 4x4 buffers (one per user).

    ``compose(a, o) = pose(T(a) T(o))`` (the offset ``o`` acts in the frame of ``a``: F_t^P of the plan) and
    ``relative(a, b) = pose(T(a)^-1 T(b))``, so ``compose(a, relative(a, b)) = b``.
    """

    def __init__(self) -> None:
        self._A = np.eye(4)
        self._B = np.eye(4)
        self._C = np.eye(4)

    def compose(self, a: Array, o: Array, out: Array, T_a: Array | None = None) -> Array:
        """``out (6,)`` = ``pose(T(a) T(o))``; returns ``out``. ``T_a (4, 4)``, if given, is ``T(a)`` already
        computed (by :func:`T_from_pose_into`: e.g. :attr:`PlanData.T_platform_top`)."""
        A = T_from_pose_into(a, self._A) if T_a is None else T_a
        B = T_from_pose_into(o, self._B)
        return pose_from_T_into(np.matmul(A, B, out=self._C), out)

    def relative(self, a: Array, b: Array, out: Array, T_b: Array | None = None,
                 T_a: Array | None = None) -> Array:
        """``out (6,)`` = ``pose(T(a)^-1 T(b))``; returns ``out``. ``T_b (4, 4)``, if given, receives ``T(b)``
        (the caller's copy of it, not computed twice); ``T_a (4, 4)``, if given, is ``T(a)`` already computed
        (by :func:`T_from_pose_into`)."""
        A = T_from_pose_into(a, self._A) if T_a is None else T_a
        B = T_from_pose_into(b, self._B if T_b is None else T_b)
        C = self._C
        R = A[:3, :3].T
        np.matmul(R, B[:3, :3], out=C[:3, :3])
        C[:3, 3] = R @ (B[:3, 3] - A[:3, 3])
        return pose_from_T_into(C, out)
