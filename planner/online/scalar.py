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

    def __init__(self, compiled: bool = True) -> None:
        self._A = np.eye(4)
        self._B = np.eye(4)
        self._C = np.eye(4)
        self._compiled = compiled
        self._k: tuple | None = None

    def _kernels(self) -> tuple | None:
        """The compiled ``(compose, relative)`` if enabled and available (looked up once)."""
        if self._k is None:
            self._k = (_pose_kernels() if self._compiled else None) or ()
        return self._k or None

    def compose(self, a: Array, o: Array, out: Array, T_a: Array | None = None) -> Array:
        """``out (6,)`` = ``pose(T(a) T(o))``; returns ``out``. ``T_a (4, 4)``, if given, is ``T(a)`` already
        computed (by :func:`T_from_pose_into`: e.g. :attr:`PlanData.T_platform_top`); then, with numba, one
        compiled call (bitwise the Python path's, tested)."""
        if T_a is not None and o.dtype == np.float64 and out.dtype == np.float64:
            kern = self._kernels()
            if kern is not None:
                kern[0](T_a, o, self._B, self._C, out)
                return out
        A = T_from_pose_into(a, self._A) if T_a is None else T_a
        B = T_from_pose_into(o, self._B)
        return pose_from_T_into(np.matmul(A, B, out=self._C), out)

    def relative(self, a: Array, b: Array, out: Array, T_b: Array | None = None,
                 T_a: Array | None = None) -> Array:
        """``out (6,)`` = ``pose(T(a)^-1 T(b))``; returns ``out``. ``T_b (4, 4)``, if given, receives ``T(b)``
        (the caller's copy of it, not computed twice); ``T_a (4, 4)``, if given, is ``T(a)`` already computed
        (by :func:`T_from_pose_into`); then, with numba, one compiled call (bitwise the Python path's)."""
        if T_a is not None and b.dtype == np.float64 and out.dtype == np.float64:
            kern = self._kernels()
            if kern is not None:
                kern[1](T_a, b, self._B if T_b is None else T_b, self._C, out)
                return out
        A = T_from_pose_into(a, self._A) if T_a is None else T_a
        B = T_from_pose_into(b, self._B if T_b is None else T_b)
        C = self._C
        R = A[:3, :3].T
        np.matmul(R, B[:3, :3], out=C[:3, :3])
        C[:3, 3] = R @ (B[:3, 3] - A[:3, 3])
        return pose_from_T_into(C, out)


# ---------------------------------------------------------------------------------------------------------
# PoseAlgebra's compiled path (numba; the constraints/cell_margins.py pattern): the same IEEE arithmetic in
# the same order as the Python twins above, the 4x4/3x3 products and the 3x3-by-vector product as numpy's BLAS
# computes them here (one FMA chain per entry, k in order) and math.hypot as CPython computes it (its
# vector_norm: correctly rounded), so the compiled results are the Python path's bitwise (tested).

_fma = None  # set by _pose_kernels (the fused multiply-add of planner.online.compensation)
_mm = None
_hyp = None
_tfp = None
_pft = None


def _hypot(a, b):  # noqa: ANN001, ANN202 - numba types it from the call
    """CPython's ``math.hypot(a, b)`` (Modules/mathmodule.c ``vector_norm``, n = 2)."""
    x0, x1 = abs(a), abs(b)
    mx = x0 if x0 > x1 else x1
    if math.isinf(x0) or math.isinf(x1):
        return math.inf
    if math.isnan(x0) or math.isnan(x1):
        return math.nan
    if mx == 0.0:
        return mx
    e = math.frexp(mx)[1]
    unit = 1.0
    if e < -1023:                           # subnormal: scale to normal numbers first
        unit = 2.2250738585072014e-308
        x0, x1, mx = x0 / unit, x1 / unit, mx / unit
        e = math.frexp(mx)[1]
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x in (x0 * scale, x1 * scale):
        z = x * x
        zz = _fma(x, x, -z)
        s = csum + z
        frac2 += (csum - s) + z
        csum = s
        frac1 += zz
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    z = -h * h
    zz = _fma(-h, h, -z)
    s = csum + z
    frac2 += (csum - s) + z
    csum = s
    frac1 += zz
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return unit * (h / scale)


def _T_from_pose_k(p, out):  # noqa: ANN001, ANN202
    """:func:`T_from_pose_into`."""
    a, b, g = p[3], p[4], p[5]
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
    out[0, 3] = p[0]
    out[1, 3] = p[1]
    out[2, 3] = p[2]
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


def _pose_from_T_k(C, out):  # noqa: ANN001, ANN202
    """:func:`pose_from_T_into`."""
    out[0], out[1], out[2] = C[0, 3], C[1, 3], C[2, 3]
    sb = max(-1.0, min(1.0, -C[2, 0]))
    cb = _hyp(C[2, 1], C[2, 2])
    out[3] = math.atan2(C[1, 0], C[0, 0])
    out[4] = math.atan2(sb, cb)
    out[5] = math.atan2(C[2, 1], C[2, 2])


def _compose_kernel(A, o, B, C, out):  # noqa: ANN001, ANN202
    """:meth:`PoseAlgebra.compose` with ``A = T(a)`` given."""
    _tfp(o, B)
    _mm(A, B, C, 4)
    _pft(C, out)
    return 0


def _relative_kernel(A, b, B, C, out):  # noqa: ANN001, ANN202
    """:meth:`PoseAlgebra.relative` with ``A = T(a)`` given; ``B`` receives ``T(b)``."""
    _tfp(b, B)
    for i in range(3):
        for j in range(3):
            s = A[0, i] * B[0, j]
            s = _fma(A[1, i], B[1, j], s)
            C[i, j] = _fma(A[2, i], B[2, j], s)
    v0, v1, v2 = B[0, 3] - A[0, 3], B[1, 3] - A[1, 3], B[2, 3] - A[2, 3]
    for i in range(3):
        s = A[0, i] * v0
        s = _fma(A[1, i], v1, s)
        C[i, 3] = _fma(A[2, i], v2, s)
    _pft(C, out)
    return 0


_POSE_KERNELS: tuple | None = None


def _pose_kernels() -> tuple | None:
    """``(compose, relative)`` compiled (once per process, cached on disk), or ``None`` without numba."""
    global _POSE_KERNELS, _fma, _mm, _hyp, _tfp, _pft
    if _POSE_KERNELS is None:
        from . import compensation

        if compensation._flange_fast() is None:
            return None
        import numba

        _fma, _mm = compensation._fma, compensation._mm
        jit = numba.njit(cache=True, fastmath=False)
        _hyp = jit(_hypot)
        _tfp = jit(_T_from_pose_k)
        _pft = jit(_pose_from_T_k)
        _POSE_KERNELS = (jit(_compose_kernel), jit(_relative_kernel))
    return _POSE_KERNELS
