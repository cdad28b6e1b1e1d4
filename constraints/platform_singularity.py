"""Singularities of the 6-RSS platform (thesis §4.4.1, Eq. 4-14..4-18: ``A v = B theta_dot``).

- **First kind** (``det B = 0``): a leg's rod is perpendicular to its crank end's velocity (the ball of radius
  L about T_i is tangent to the crank circle at B_i, Fig. 4.4 c). ``B_ii = r_i (T_i - B_i) · t_i`` with the
  crank tangent ``t_i``, so the per-leg measure ``leg_tangency_i = B_ii / (r_i L_i)`` is the cosine of the
  angle between the rod and the crank-end velocity, in [-1, 1], 0 exactly on the first-kind set
  (``= -s_i sqrt(D_i) / L_i`` with the IK discriminant ``D_i``: the edge of the leg's reach).
- **Second kind** (``det A = 0``): the six rod lines (rows ``[n_i, (R t_i) x n_i]``, Plücker coordinates)
  become linearly dependent and the top gains a motion with locked cranks.

``A`` has rows ``[e_i, (R t_i) x e_i]`` with ``e_i = T_i - B_i`` [m, m^2], so ``det A`` is in [m^9]; the
*normalised* matrix ``A_n`` has rows ``[n_i, ((R t_i) x n_i) / ell]`` (unit rod directions, moments over the
top radius ``ell = mean |t_i|``), dimensionless: its determinant and 2-norm condition number are the
readable measures.

The thesis takes the actuator box ``|theta_i| <= 0.9948 rad`` as singularity- and bifurcation-free
(§4.3.1). For this model (calibrated lengths, DESIGN.md layout) that holds for the second kind (over the
box, ``cond(A_n) < 2.5`` and ``det A_n`` changes by < 1 %), but **not entirely for the first kind**: on the
straight line in crank space from home to most corners of the 6-D box (53 of 64) a leg reaches tangency
(``D_i = 0``) at 78-97 % of the range, so poses whose cranks are all inside the box can still be
first-kind singular.
:func:`in_singularity_free_box` therefore also takes a minimum leg tangency, and :func:`tangency_margins`
(with its SX twin) gives the margin the QP/NLP should keep (``sqrt(D_i)/L_i >= minimum``).
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics.cell import N_JOINTS
from kinematics.errors import InvalidInputError
from kinematics.platform import PlatformUnreachableError, Rss6Platform
from kinematics.transforms import as_array, euler_zyx_rate_matrix

from .margin import Array, Margin

__all__ = [
    "DEFAULT_MIN_TANGENCY",
    "PlatformSingularity",
    "in_singularity_free_box",
    "platform_singularity",
    "tangency_margins",
    "tangency_margins_sx",
]

DEFAULT_MIN_TANGENCY = 0.05  # |cos| of the rod/crank-velocity angle; crank speed gain <= 20 (assumption)


class PlatformSingularity(NamedTuple):
    """Singularity measures of the platform at poses ``(...)``.

    Attributes:
        det_A: ``(...)`` det A of Eq. 4-18 [m^9] (its sign is the assembly mode).
        det_A_unit: ``(...)`` det of the normalised A_n (dimensionless).
        cond_A: ``(...)`` 2-norm condition number of A_n (inf when singular).
        det_B: ``(...)`` det B = prod B_ii [m^12].
        cond_B: ``(...)`` max |B_ii| / min |B_ii|.
        leg_tangency: ``(..., 6)`` B_ii / (r_i L_i) in [-1, 1]; 0 = first-kind singular leg.
        theta: ``(..., 6)`` crank angles [rad] at the pose.
    """

    det_A: Array
    det_A_unit: Array
    cond_A: Array
    det_B: Array
    cond_B: Array
    leg_tangency: Array
    theta: Array


def platform_singularity(platform: Rss6Platform, pose: ArrayLike) -> PlatformSingularity:
    """Singularity measures at platform poses ``(..., 6)`` (x, y, z [m], alpha, beta, gamma [rad]) of F_t^P in
    F_b. Raises :class:`kinematics.platform.PlatformUnreachableError` if a leg is out of reach."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape[-1:] != (6,):
        raise InvalidInputError(f"pose: expected shape (..., 6), got {pose.shape}")
    P = platform.params
    theta = platform.ik(pose)
    A, B = platform.jacobians(pose)
    b = np.diagonal(B, axis1=-2, axis2=-1)
    ell = float(np.mean(np.linalg.norm(P.T, axis=1)))
    An = A / P.L[:, None]
    An[..., 3:] /= ell
    sv = np.linalg.svd(An, compute_uv=False)
    with np.errstate(divide="ignore"):
        cond_A = sv[..., 0] / sv[..., -1]
        cond_B = np.max(np.abs(b), axis=-1) / np.min(np.abs(b), axis=-1)
    return PlatformSingularity(
        np.linalg.det(A), np.linalg.det(An), cond_A, np.prod(b, axis=-1), cond_B, b / (P.r * P.L), theta
    )


def in_singularity_free_box(
    platform: Rss6Platform, pose: ArrayLike, margin: float = 0.0, min_tangency: float = 0.0
) -> NDArray[np.bool_]:
    """``(...)`` bool at poses ``(..., 6)``: every leg reachable, ``|theta_i| <= theta_limit - margin`` [rad]
    and ``|leg_tangency_i| = sqrt(D_i) / L_i >= min_tangency`` (see the module docstring for why the box
    alone is not enough)."""
    for nm, v in (("margin", margin), ("min_tangency", min_tangency)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0.0):
            raise InvalidInputError(f"{nm}: must be a finite number >= 0, got {v!r}")
    det = platform.ik_detail(pose)
    inside = np.abs(np.where(det.reachable, det.theta, np.inf)) <= platform.params.theta_limit - margin
    tang = np.sqrt(np.maximum(det.discriminant, 0.0)) / platform.params.L >= min_tangency
    return np.all(inside & tang & det.reachable, axis=-1)


def tangency_margins(
    platform: Rss6Platform, pose: ArrayLike, minimum: float = DEFAULT_MIN_TANGENCY
) -> Margin:
    """Six rows ``leg{i}_tangency`` = ``sqrt(D_i) / L_i - minimum`` (dimensionless) at one pose ``(6,)``;
    gradient over the 13 cell joints (pose columns 6..11). Raises
    :class:`kinematics.platform.PlatformUnreachableError` if a leg is out of reach.

    With ``d_i = T_i - A_i``: ``dD_i / d d_i = 2 (x_i u_i + z_i w_i - p_i d_i / r_i)``
    (``w_i`` = ``params.crank_perp``); the pose derivative follows as in
    :func:`constraints.limits.crank_angles_and_gradient`.
    """
    pose = as_array(pose, "pose", (6,))
    if pose.shape != (6,):
        raise InvalidInputError(f"pose: expected shape (6,), got {pose.shape}")
    P = platform.params
    R = platform.T_base_top(pose)[:3, :3]
    Rt = P.T @ R.T
    d = Rt + pose[:3] - P.A
    x = np.sum(d * P.crank_dir, axis=1)
    z = np.sum(d * P.crank_perp, axis=1)
    p = (np.sum(d * d, axis=1) + P.r**2 - P.L**2) / (2.0 * P.r)
    D = x * x + z * z - p * p
    if D.min() < 0.0:
        legs = tuple(int(i) + 1 for i in np.flatnonzero(D < 0.0))
        raise PlatformUnreachableError(f"pose: leg(s) {list(legs)} out of reach", legs=legs)
    sq = np.sqrt(D)
    W = x[:, None] * P.crank_dir - (p / P.r)[:, None] * d
    W += z[:, None] * P.crank_perp
    W /= (sq * P.L)[:, None]  # d (sqrt(D_i)/L_i) / d d_i
    grad = np.zeros((6, N_JOINTS))
    grad[:, 6:9] = W
    grad[:, 9:12] = np.cross(Rt, W) @ euler_zyx_rate_matrix(pose)
    return Margin(sq / P.L - minimum, grad, tuple(f"leg{i + 1}_tangency" for i in range(6)))


def tangency_margins_sx(platform: Rss6Platform, pose: ca.SX, minimum: float = DEFAULT_MIN_TANGENCY) -> ca.SX:
    """SX ``(6, 1)`` twin of :func:`tangency_margins` via
    :func:`kinematics.platform_casadi.platform_ik_expressions`."""
    from kinematics.platform_casadi import platform_ik_expressions

    _, disc = platform_ik_expressions(platform.params, pose)
    return ca.sqrt(disc) / ca.DM(platform.params.L) - minimum
