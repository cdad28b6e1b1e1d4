"""Batched rigid transforms, ZYX Euler angles (Eq. 5-3), SO(3) exp/log and the pose error.

Conventions:
- a pose is a homogeneous matrix ``(..., 4, 4)``; ``T_a_b`` is the pose of frame b seen from frame a;
- Euler angles follow Eq. 5-3: ``R = Rz(alpha) @ Ry(beta) @ Rx(gamma)``; a pose vector is
  ``(x, y, z, alpha, beta, gamma)`` in [m] and [rad];
- :func:`pose_error` is the one 6-vector error used everywhere: ``[p_target - p; log(R_target R^T)]``,
  both parts expressed in the common (left) frame, so that for a geometric Jacobian ``J`` (base-aligned
  ``[v; w]``) a small joint step ``dq`` changes the error by ``-J dq``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError

Array = NDArray[np.float64]
_SMALL = 16  # 1-D arrays up to this size are checked in pure Python (one joint vector or pose)

__all__ = [
    "as_array",
    "check_finite",
    "check_transform",
    "check_rotation",
    "rot_x",
    "rot_y",
    "rot_z",
    "trans",
    "make_T",
    "inv_T",
    "matrix_from_euler_zyx",
    "euler_zyx_from_matrix",
    "T_from_pose",
    "pose_from_T",
    "skew",
    "so3_exp",
    "so3_exp_one",
    "so3_log",
    "T_from_twist",
    "pose_error",
    "interpolate_T",
    "euler_zyx_rate_matrix",
    "CH3_TO_ZUP",
    "from_chapter3",
    "to_chapter3",
    "chapter3_offset_pose",
    "from_chapter3_offset",
]


def as_array(x: ArrayLike, name: str, shape_tail: tuple[int, ...] | None = None) -> Array:
    """Convert to a float64 array, checking the trailing shape and finiteness (error names ``name``)."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name}: cannot be read as a float array ({exc})") from None
    if shape_tail is not None:
        k = len(shape_tail)
        if a.ndim < k or a.shape[a.ndim - k :] != shape_tail:
            want = "(..., " + ", ".join(map(str, shape_tail)) + ")"
            raise InvalidInputError(f"{name}: expected shape {want}, got {a.shape}")
    check_finite(a, name)
    return a


def check_finite(a: Array, name: str) -> None:
    """Raise :class:`InvalidInputError` naming ``name`` and the first bad index if ``a`` has NaN/inf."""
    if a.ndim == 1 and a.size <= _SMALL and math.isfinite(sum(a.tolist())):
        return  # fast path (one joint vector or pose): a finite sum proves every entry finite
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0]
        raise InvalidInputError(
            f"{name}: non-finite value {a[tuple(bad)]} at index {tuple(int(i) for i in bad)}"
        )


def _is_rotation(rows: list[list[float]], tol: float) -> bool:
    """Pure-``math`` test of one 3x3 ``rows`` (the first three entries of each row): orthonormal, det = +1."""
    (a, b, c), (d, e, f), (g, h, i) = rows[0][:3], rows[1][:3], rows[2][:3]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    # NaN fails every comparison, so a non-finite entry never passes
    return (
        abs(a * a + d * d + g * g - 1.0) <= tol
        and abs(b * b + e * e + h * h - 1.0) <= tol
        and abs(c * c + f * f + i * i - 1.0) <= tol
        and abs(a * b + d * e + g * h) <= tol
        and abs(a * c + d * f + g * i) <= tol
        and abs(b * c + e * f + h * i) <= tol
        and abs(det - 1.0) <= tol
    )


def _rotation_residuals(R: Array) -> tuple[Array, Array]:
    """``max |R^T R - I|`` and ``det R`` for ``R (..., 3, 3)``, entrywise (no per-matrix LAPACK calls)."""
    c = [[R[..., k, j] for j in range(3)] for k in range(3)]  # c[k][j] = R[..., k, j]
    err: Array | None = None
    for i in range(3):
        for j in range(i, 3):
            g = c[0][i] * c[0][j] + c[1][i] * c[1][j] + c[2][i] * c[2][j]
            r = np.abs(g - 1.0) if i == j else np.abs(g)
            err = r if err is None else np.maximum(err, r)
    (a, b, cc), (d, e, f), (g, h, k) = c
    det = a * (e * k - f * h) - b * (d * k - f * g) + cc * (d * h - e * g)
    assert err is not None  # the loop above ran
    return err, det


def check_rotation(R: Array, name: str, tol: float = 1e-6) -> None:
    """Raise if ``R (..., 3, 3)`` is not a proper rotation (orthonormal, det = +1) within ``tol``."""
    if R.shape == (3, 3) and _is_rotation(R.tolist(), tol):
        return  # fast path (single pose, online use)
    err, det = _rotation_residuals(R)
    bad = (err > tol) | (np.abs(det - 1.0) > tol)
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(np.atleast_1d(bad))[0]) if np.ndim(bad) else ()
        e = np.atleast_1d(err)[idx] if idx else float(err)
        d = np.atleast_1d(det)[idx] if idx else float(det)
        raise InvalidInputError(
            f"{name}: rotation part is not orthonormal at index {idx} (|R^T R - I| = {e:.3g}, det = {d:.6g})"
        )


def check_transform(T: ArrayLike, name: str = "T", tol: float = 1e-6) -> Array:
    """Validate a homogeneous transform ``(..., 4, 4)``: shape, finiteness, rotation, last row."""
    if (
        type(T) is np.ndarray and T.shape == (4, 4) and T.dtype == np.float64
    ):  # fast path (one pose, online use)
        rows = T.tolist()
        r3 = rows[3]
        if (
            math.isfinite(rows[0][3] + rows[1][3] + rows[2][3])
            and abs(r3[0]) <= tol
            and abs(r3[1]) <= tol
            and abs(r3[2]) <= tol
            and abs(r3[3] - 1.0) <= tol
            and _is_rotation(rows, tol)
        ):
            return T
    T = as_array(T, name, (4, 4))
    if np.any(np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])) > tol):
        raise InvalidInputError(f"{name}: last row must be [0, 0, 0, 1]")
    check_rotation(T[..., :3, :3], name, tol)
    return T


def _rot(axis: int, angle: ArrayLike) -> Array:
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def rot_x(angle: ArrayLike) -> Array:
    """Rotation ``(..., 3, 3)`` about x by ``angle`` [rad]."""
    return _rot(0, angle)


def rot_y(angle: ArrayLike) -> Array:
    """Rotation ``(..., 3, 3)`` about y by ``angle`` [rad]."""
    return _rot(1, angle)


def rot_z(angle: ArrayLike) -> Array:
    """Rotation ``(..., 3, 3)`` about z by ``angle`` [rad]."""
    return _rot(2, angle)


def make_T(R: ArrayLike | None = None, p: ArrayLike | None = None) -> Array:
    """Homogeneous transform ``(..., 4, 4)`` from a rotation ``(..., 3, 3)`` and a translation
    ``(..., 3)`` [m]."""
    R = np.eye(3) if R is None else np.asarray(R, dtype=float)
    p = np.zeros(3) if p is None else np.asarray(p, dtype=float)
    batch = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def trans(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Array:
    """Pure translation ``(4, 4)`` [m]."""
    return make_T(None, [x, y, z])


def inv_T(T: ArrayLike) -> Array:
    """Inverse of rigid transforms ``(..., 4, 4)``."""
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_T(Rt, -(Rt @ T[..., :3, 3:4])[..., 0])


def matrix_from_euler_zyx(alpha: ArrayLike, beta: ArrayLike, gamma: ArrayLike) -> Array:
    """Eq. 5-3: ``R = Rz(alpha) Ry(beta) Rx(gamma)``, angles [rad], batched."""
    return rot_z(alpha) @ rot_y(beta) @ rot_x(gamma)


def euler_zyx_from_matrix(R: ArrayLike) -> Array:
    """Inverse of :func:`matrix_from_euler_zyx`: ``(..., 3, 3)`` -> ``(..., 3)`` (alpha, beta, gamma) [rad].

    beta is in [-pi/2, pi/2]; at beta = ±pi/2 (gimbal lock) gamma is set to 0.
    """
    R = np.asarray(R, dtype=float)
    sb = np.clip(-R[..., 2, 0], -1.0, 1.0)
    beta = np.arcsin(sb)
    cb = np.sqrt(R[..., 2, 1] ** 2 + R[..., 2, 2] ** 2)
    lock = cb < 1e-12
    alpha = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    gamma = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    beta = np.where(lock, np.sign(sb) * np.pi / 2, np.arctan2(sb, cb))
    return np.stack([alpha, beta, gamma], axis=-1)


def T_from_pose(pose: ArrayLike) -> Array:
    """Pose vector ``(..., 6)`` = (x, y, z [m], alpha, beta, gamma [rad]) -> ``(..., 4, 4)``."""
    pose = as_array(pose, "pose", (6,))
    return make_T(matrix_from_euler_zyx(pose[..., 3], pose[..., 4], pose[..., 5]), pose[..., :3])


def pose_from_T(T: ArrayLike) -> Array:
    """``(..., 4, 4)`` -> pose vector ``(..., 6)`` (x, y, z, alpha, beta, gamma)."""
    T = np.asarray(T, dtype=float)
    return np.concatenate([T[..., :3, 3], euler_zyx_from_matrix(T[..., :3, :3])], axis=-1)


def skew(w: ArrayLike) -> Array:
    """Skew-symmetric matrix ``(..., 3, 3)`` of ``w (..., 3)``: ``skew(w) @ v == cross(w, v)``."""
    w = np.asarray(w, dtype=float)
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -w[..., 2], w[..., 1]
    S[..., 1, 0], S[..., 1, 2] = w[..., 2], -w[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -w[..., 1], w[..., 0]
    return S


def so3_exp(w: ArrayLike) -> Array:
    """Rotation ``(..., 3, 3)`` of the rotation vector ``w (..., 3)`` [rad] (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = skew(w)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + a * K + b * (K @ K)


def so3_exp_one(wx: float, wy: float, wz: float, out: Array | None = None) -> Array:
    """Rodrigues ``(3, 3)`` of one rotation vector [rad] in scalar math (no batching overhead; the same
    rotation as :func:`so3_exp`). Writes into ``out`` when given (no allocation)."""
    th2 = wx * wx + wy * wy + wz * wz
    if th2 < 1e-16:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    R = np.empty((3, 3)) if out is None else out
    R[0, 0] = 1.0 - b * (wy * wy + wz * wz)
    R[0, 1] = -a * wz + b * wx * wy
    R[0, 2] = a * wy + b * wx * wz
    R[1, 0] = a * wz + b * wx * wy
    R[1, 1] = 1.0 - b * (wx * wx + wz * wz)
    R[1, 2] = -a * wx + b * wy * wz
    R[2, 0] = -a * wy + b * wx * wz
    R[2, 1] = a * wx + b * wy * wz
    R[2, 2] = 1.0 - b * (wx * wx + wy * wy)
    return R


def so3_log(R: ArrayLike) -> Array:
    """Rotation vector ``(..., 3)`` [rad] of ``R (..., 3, 3)``, angle in [0, pi]; accurate near 0 and pi."""
    R = np.asarray(R, dtype=float)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    c = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = 0.5 * np.linalg.norm(v, axis=-1)
    th = np.arctan2(s, c)
    small = th < 1e-6
    fac = np.where(small, 0.5 + th**2 / 12.0, th / (2.0 * np.where(small, 1.0, np.sin(th))))
    w = fac[..., None] * v
    near_pi = c < -0.99
    if np.any(near_pi):
        # axis from the symmetric part: R + I = 2 n n^T (1 - cos) + ..., robust near pi
        Rp = R[near_pi]
        thp = th[near_pi]
        B = (Rp + np.swapaxes(Rp, -1, -2)) / 2.0 - np.cos(thp)[..., None, None] * np.eye(3)
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        col = B[np.arange(len(k)), :, k]
        n = col / np.linalg.norm(col, axis=-1, keepdims=True)
        vp = v[near_pi]
        sgn = np.where(np.sum(n * vp, axis=-1) < 0, -1.0, 1.0)
        w[near_pi] = (sgn * thp)[..., None] * n
    return w


def T_from_twist(xi: ArrayLike) -> Array:
    """Small-motion transform from a twist ``(..., 6)`` = [dp; dw]: rotation exp(dw), translation dp.

    This is the update used by the Newton iterations (translation and rotation decoupled), not the SE(3)
    exponential.
    """
    xi = np.asarray(xi, dtype=float)
    return make_T(so3_exp(xi[..., 3:]), xi[..., :3])


def pose_error(T: ArrayLike, T_target: ArrayLike) -> Array:
    """The pose error ``(..., 6)``: ``[p_target - p; log(R_target R^T)]`` in the common frame [m, rad]."""
    T = np.asarray(T, dtype=float)
    T_target = np.asarray(T_target, dtype=float)
    dp = T_target[..., :3, 3] - T[..., :3, 3]
    dw = so3_log(T_target[..., :3, :3] @ np.swapaxes(T[..., :3, :3], -1, -2))
    return np.concatenate([dp, dw], axis=-1)


def interpolate_T(T0: ArrayLike, T1: ArrayLike, s: ArrayLike) -> Array:
    """Pose between ``T0`` and ``T1`` at fraction ``s``: linear translation, geodesic rotation."""
    T0, T1 = np.asarray(T0, float), np.asarray(T1, float)
    s = np.asarray(s, float)[..., None]
    w = so3_log(T1[..., :3, :3] @ np.swapaxes(T0[..., :3, :3], -1, -2))
    R = so3_exp(s * w) @ T0[..., :3, :3]
    return make_T(R, (1 - s) * T0[..., :3, 3] + s * T1[..., :3, 3])


def euler_zyx_rate_matrix(pose: ArrayLike) -> Array:
    """``E (..., 3, 3)`` with ω = E · (α̇, β̇, γ̇) for R = Rz(α)Ry(β)Rx(γ) (ω in the left frame).

    ``pose`` is a pose vector ``(..., 6)`` (only α and β are used).
    """
    pose = np.asarray(pose, dtype=float)
    a, b = pose[..., 3], pose[..., 4]
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    E = np.zeros(pose.shape[:-1] + (3, 3))
    E[..., 2, 0] = 1.0
    E[..., 0, 1], E[..., 1, 1] = -sa, ca
    E[..., 0, 2], E[..., 1, 2], E[..., 2, 2] = ca * cb, sa * cb, -sb
    return E


# ---------------------------------------------------------------------------------------------- chapter 3
# Chapter 3 of the thesis writes the platform with y up (Eq. 3-1/3-3 have y = 0 in the hexagon planes, the
# rim is "a straight line on the x-z plane"); chapters 5-7 and this code use z up. The one mapping, a proper
# rotation (x stays, chapter 3's y becomes z, chapter 3's z becomes -y): X = x, Y = -z, Z = y.
CH3_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def from_chapter3(v: ArrayLike) -> Array:
    """A vector or axis ``(..., 3)`` written in chapter 3's y-up frame, in the z-up frame (same unit)."""
    v = as_array(v, "v", (3,))
    return v @ CH3_TO_ZUP.T


def to_chapter3(v: ArrayLike) -> Array:
    """Inverse of :func:`from_chapter3`: a z-up vector ``(..., 3)`` in chapter 3's y-up frame."""
    v = as_array(v, "v", (3,))
    return v @ CH3_TO_ZUP


def chapter3_offset_pose(translation: ArrayLike, axis: ArrayLike, angle: float) -> Array:
    """Pose vector ``(6,)`` (x, y, z [m], alpha, beta, gamma [rad], Eq. 5-3, z up) of an offset quoted in
    chapter 3: translate by ``translation (3,)`` [m] and rotate by ``angle`` [rad] about the unit
    ``axis (3,)``, both written in chapter 3's y-up frame."""
    t = from_chapter3(translation)
    a = from_chapter3(axis)
    n = float(np.linalg.norm(a))
    if not n > 0:
        raise InvalidInputError(
            f"chapter3_offset_pose: axis must be non-zero, got {np.asarray(axis).tolist()}"
        )
    R = so3_exp(a / n * float(angle))
    return np.concatenate([t, euler_zyx_from_matrix(R)])


def from_chapter3_offset() -> Array:
    """The §3.4.2 bowl offset of the platform, "rotating O_P about X by 4°, translating it by 13 mm along y,
    8 mm in z" (chapter 3, y up), as a z-up pose vector: (0, -8, +13) mm, +4° about X."""
    return chapter3_offset_pose([0.0, 0.013, 0.008], [1.0, 0.0, 0.0], math.radians(4.0))
