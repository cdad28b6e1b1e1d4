"""Geometric fits and the frame definitions of thesis §5.3.

Fits (all points in one measurement frame, [m]):

- :func:`fit_plane` — total least squares (SVD of the centred points);
- :func:`fit_sphere` — spherical-joint centres from probe points (algebraic fit, refined geometrically
  with ``scipy.optimize.least_squares``);
- :func:`fit_circle` — revolute-joint centres from a target swept by a motor (a 3-D circle: plane and
  circle fitted jointly on geometric distances; exact through 3 points).

Frame definitions (thesis §5.3.1/§5.3.2), each returning a :class:`FrameDefinition` whose ``T`` is the
pose of the defined frame in the measurement frame:

- :func:`define_base_frame` — F_b: x-y plane = the base plate's surface; the revolute centres A'_i are
  projected onto it (A_i); origin = centre of the circle through the A_i; x towards the midpoint of
  A2A3; z up (towards the upper platform);
- :func:`define_platform_frame` — F_t^P: the same with the spherical-joint centres T_i, the upper
  platform's top surface and the midpoint of T2T3; z pointing away from the base;
- :func:`define_roller_frame` — F_t^S: origin at the roller press point, z perpendicular to the flange
  surface, x along the intersection line of the two planar faces of the placement head.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from .errors import InvalidInputError
from .transforms import as_array, so3_exp

Array = NDArray[np.float64]

__all__ = [
    "CircleFit",
    "FrameDefinition",
    "PlaneFit",
    "SphereFit",
    "define_base_frame",
    "define_platform_frame",
    "define_roller_frame",
    "fit_circle",
    "fit_circle_2d",
    "fit_plane",
    "fit_sphere",
    "frame_from_axes",
    "point_plane_distance",
    "project_onto_plane",
]

_DEGENERATE = 1e-9


class PlaneFit(NamedTuple):
    """A fitted plane ``{x : normal . (x - point) = 0}``."""

    point: Array
    """``(3,)`` centroid of the points, on the plane [m]."""
    normal: Array
    """``(3,)`` unit normal."""
    rms: float
    """RMS point-to-plane distance [m]."""


class SphereFit(NamedTuple):
    """A fitted sphere."""

    centre: Array
    """``(3,)`` [m]."""
    radius: float
    """[m]."""
    rms: float
    """RMS radial residual [m]."""


class CircleFit(NamedTuple):
    """A fitted circle in 3-D."""

    centre: Array
    """``(3,)`` [m]."""
    normal: Array
    """``(3,)`` unit normal of the circle's plane (right-handed with the point order when possible)."""
    radius: float
    """[m]."""
    rms: float
    """RMS geometric residual (in-plane and out-of-plane combined, per point) [m]."""


class FrameDefinition(NamedTuple):
    """A frame defined from measured features."""

    T: Array
    """``(4, 4)`` pose of the defined frame in the measurement frame [m]."""
    points: Array
    """``(k, 3)`` the feature points (joint centres) expressed in the defined frame [m]."""
    projected: Array
    """``(k, 3)`` the feature points projected onto the x-y plane, in the defined frame (z = 0) [m]."""
    circle_rms: float
    """RMS residual of the circle through the projected points [m] (0 for a perfect hexagon)."""


def _points(x: ArrayLike, name: str, at_least: int) -> Array:
    p = as_array(x, name, (3,))
    if p.ndim != 2:
        raise InvalidInputError(f"{name}: expected shape (n, 3), got {p.shape}")
    if p.shape[0] < at_least:
        raise InvalidInputError(f"{name}: at least {at_least} points are needed, got {p.shape[0]}")
    return p


def _svd_centred(p: Array) -> tuple[Array, Array, Array]:
    c = p.mean(axis=0)
    _, s, Vt = np.linalg.svd(p - c)
    s = np.concatenate([s, np.zeros(3 - s.size)])
    return c, s, Vt


def fit_plane(points: ArrayLike, up: ArrayLike | None = None) -> PlaneFit:
    """Total-least-squares plane through ``points (n >= 3, 3)`` [m].

    ``up (3,)``, if given, orients the normal so that ``normal . up > 0``.
    Raises :class:`InvalidInputError` for collinear or coincident points.
    """
    p = _points(points, "points", 3)
    c, s, Vt = _svd_centred(p)
    if s[1] <= _DEGENERATE * max(s[0], 1e-300):
        raise InvalidInputError("points: collinear or coincident points do not define a plane")
    n = Vt[2]
    if up is not None:
        u = as_array(up, "up", (3,))
        if np.dot(n, u) < 0:
            n = -n
    d = (p - c) @ n
    return PlaneFit(c, n, float(np.sqrt(np.mean(d**2))))


def project_onto_plane(points: ArrayLike, plane: PlaneFit) -> Array:
    """Orthogonal projection ``(..., 3)`` of ``points (..., 3)`` onto ``plane`` [m]."""
    p = as_array(points, "points", (3,))
    d = (p - plane.point) @ plane.normal
    return p - d[..., None] * plane.normal


def point_plane_distance(points: ArrayLike, plane: PlaneFit) -> Array:
    """Signed distance ``(...)`` [m] of ``points (..., 3)`` from ``plane`` (positive on the normal's side)."""
    p = as_array(points, "points", (3,))
    return (p - plane.point) @ plane.normal


def fit_sphere(points: ArrayLike) -> SphereFit:
    """Sphere through ``points (n >= 4, 3)`` [m] (e.g. probe touches on a spherical joint).

    Algebraic fit ``|p|^2 = 2 c.p + k`` followed by a geometric refinement of ``|p - c| - R``.
    Raises :class:`InvalidInputError` for coplanar points (centre undetermined).
    """
    p = _points(points, "points", 4)
    c0, s, _ = _svd_centred(p)
    if s[2] <= _DEGENERATE * max(s[0], 1e-300):
        raise InvalidInputError("points: coplanar points do not determine a sphere's centre")
    q = p - c0  # centre for conditioning
    A = np.hstack([2.0 * q, np.ones((q.shape[0], 1))])
    sol, *_ = np.linalg.lstsq(A, np.sum(q**2, axis=1), rcond=None)
    c = sol[:3]
    R = float(np.sqrt(max(sol[3] + c @ c, 0.0)))

    def res(x: Array) -> Array:
        return np.linalg.norm(q - x[:3], axis=1) - x[3]

    def jac(x: Array) -> Array:
        d = q - x[:3]
        r = np.linalg.norm(d, axis=1, keepdims=True)
        return np.hstack([-d / np.maximum(r, 1e-300), -np.ones((q.shape[0], 1))])

    out = least_squares(res, np.r_[c, R], jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    c, R = out.x[:3], float(out.x[3])
    r = res(out.x)
    return SphereFit(c + c0, abs(R), float(np.sqrt(np.mean(r**2))))


def fit_circle_2d(points: ArrayLike) -> tuple[Array, float, float]:
    """Circle through planar ``points (n >= 3, 2)`` [m]: ``(centre (2,), radius, rms)`` (geometric fit)."""
    p = as_array(points, "points", (2,))
    if p.ndim != 2 or p.shape[0] < 3:
        raise InvalidInputError(f"points: expected (n >= 3, 2), got {p.shape}")
    c0 = p.mean(axis=0)
    q = p - c0
    s = np.linalg.svd(q, compute_uv=False)
    A = np.hstack([2.0 * q, np.ones((q.shape[0], 1))])
    if s[1] <= _DEGENERATE * max(s[0], 1e-300):
        raise InvalidInputError("points: collinear points do not determine a circle")
    sol, *_ = np.linalg.lstsq(A, np.sum(q**2, axis=1), rcond=None)
    c = sol[:2]
    R = float(np.sqrt(max(sol[2] + c @ c, 0.0)))
    if q.shape[0] > 3:

        def res(x: Array) -> Array:
            return np.linalg.norm(q - x[:2], axis=1) - x[2]

        out = least_squares(res, np.r_[c, R], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        c, R = out.x[:2], float(abs(out.x[2]))
    r = np.linalg.norm(q - c, axis=1) - R
    return c + c0, R, float(np.sqrt(np.mean(r**2)))


def _perp_basis(n: Array) -> tuple[Array, Array]:
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def fit_circle(points: ArrayLike) -> CircleFit:
    """Circle in 3-D through ``points (n >= 3, 3)`` [m] (a target swept about a revolute axis).

    The plane and the circle are fitted jointly on geometric residuals (distance from the circle's plane
    and radial distance within it), so a short arc with noise still gives a consistent axis. The normal
    is oriented so that the points turn counter-clockwise about it in their given order.
    Raises :class:`InvalidInputError` for collinear or coincident points.
    """
    p = _points(points, "points", 3)
    c0, s, Vt = _svd_centred(p)
    if s[1] <= _DEGENERATE * max(s[0], 1e-300):
        raise InvalidInputError("points: collinear or coincident points do not determine a circle")
    n0 = Vt[2]
    e1, e2 = _perp_basis(n0)
    q = p - c0
    c2, R, _ = fit_circle_2d(np.stack([q @ e1, q @ e2], axis=1))
    x0 = np.r_[c2[0] * e1 + c2[1] * e2, 0.0, 0.0, R]

    def unpack(x: Array) -> tuple[Array, Array, float]:
        n = so3_exp(x[3] * e1 + x[4] * e2) @ n0
        return x[:3], n, x[5]

    def res(x: Array) -> Array:
        c, n, r = unpack(x)
        d = q - c
        h = d @ n
        rad = np.sqrt(np.maximum(np.sum(d * d, axis=1) - h * h, 0.0))
        return np.concatenate([h, rad - r])

    x = x0
    if p.shape[0] > 3:
        x = least_squares(res, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    c, n, r = unpack(x)
    # orientation: counter-clockwise in point order
    d = q - c
    turn = np.sum(np.cross(d[:-1], d[1:]) @ n)
    if turn < 0:
        n = -n
    rr = res(x).reshape(2, -1)
    return CircleFit(c + c0, n, float(abs(r)), float(np.sqrt(np.mean(np.sum(rr**2, axis=0)))))


def frame_from_axes(origin: ArrayLike, x_dir: ArrayLike, z_dir: ArrayLike) -> Array:
    """``(4, 4)`` frame at ``origin``, z along ``z_dir``, x along ``x_dir`` made orthogonal to z."""
    o = as_array(origin, "origin", (3,))
    z = as_array(z_dir, "z_dir", (3,))
    x = as_array(x_dir, "x_dir", (3,))
    nz = np.linalg.norm(z)
    if nz < 1e-12:
        raise InvalidInputError("z_dir: zero vector")
    z = z / nz
    x = x - (x @ z) * z
    nx = np.linalg.norm(x)
    if nx < 1e-9 * max(1.0, float(np.linalg.norm(x_dir))):
        raise InvalidInputError("x_dir: parallel to z_dir, the x-axis is undetermined")
    x = x / nx
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, o
    return T


def _labelled(centres: ArrayLike, labels: Sequence[int], name: str) -> tuple[Array, list[int]]:
    c = _points(centres, name, 3)
    lab = [int(v) for v in labels]
    if len(lab) != c.shape[0]:
        raise InvalidInputError(f"labels: {len(lab)} labels for {c.shape[0]} {name}")
    if len(set(lab)) != len(lab):
        raise InvalidInputError(f"labels: duplicated joint numbers in {lab}")
    return c, lab


def _define(
    centres: Array, labels: list[int], plane: PlaneFit, pair: tuple[int, int], what: str
) -> FrameDefinition:
    for j in pair:
        if j not in labels:
            raise InvalidInputError(
                f"labels: joint {j} is needed for the x-axis of {what} (midpoint of joints {pair}), "
                f"got {labels}"
            )
    proj = project_onto_plane(centres, plane)
    e1, e2 = _perp_basis(plane.normal)
    q = proj - plane.point
    c2, _, rms = fit_circle_2d(np.stack([q @ e1, q @ e2], axis=1))
    origin = plane.point + c2[0] * e1 + c2[1] * e2
    mid = 0.5 * (proj[labels.index(pair[0])] + proj[labels.index(pair[1])])
    T = frame_from_axes(origin, mid - origin, plane.normal)
    Rt, o = T[:3, :3].T, T[:3, 3]
    return FrameDefinition(T, (centres - o) @ Rt.T, (proj - o) @ Rt.T, rms)


def define_base_frame(
    revolute_centres: ArrayLike,
    labels: Sequence[int],
    base_plane_points: ArrayLike,
    up: ArrayLike,
) -> FrameDefinition:
    """F_b (thesis §5.3.1) from the revolute-joint centres and probe points on the base plate.

    Args:
        revolute_centres: ``(k >= 3, 3)`` circle centres A'_i from motor sweeps (see :func:`fit_circle`) [m].
        labels: joint numbers (1..6) of the rows; 2 and 3 must be present (x towards the midpoint of A2A3).
        base_plane_points: ``(m >= 3, 3)`` points on the base plate's planar surface [m].
        up: ``(3,)`` a direction from the base towards the upper platform (orients z).
    """
    c, lab = _labelled(revolute_centres, labels, "revolute_centres")
    plane = fit_plane(base_plane_points, up=up)
    return _define(c, lab, plane, (2, 3), "F_b")


def define_platform_frame(
    spherical_centres: ArrayLike,
    labels: Sequence[int],
    top_plane_points: ArrayLike,
    base_point: ArrayLike,
) -> FrameDefinition:
    """F_t^P (thesis §5.3.1) from the upper spherical-joint centres and probe points on the top surface.

    Args:
        spherical_centres: ``(k >= 3, 3)`` sphere centres T_i (see :func:`fit_sphere`) [m].
        labels: joint numbers of the rows; 2 and 3 must be present (x towards the midpoint of T2T3).
        top_plane_points: ``(m >= 3, 3)`` points on the upper platform's top surface [m].
        base_point: ``(3,)`` any point on the base side; z points from the base towards the platform.
    """
    c, lab = _labelled(spherical_centres, labels, "spherical_centres")
    plane = fit_plane(top_plane_points)
    bp = as_array(base_point, "base_point", (3,))
    if np.dot(plane.point - bp, plane.normal) < 0:
        plane = plane._replace(normal=-plane.normal)
    return _define(c, lab, plane, (2, 3), "F_t^P")


def define_roller_frame(
    press_point: ArrayLike,
    flange_points: ArrayLike,
    head_face_a: ArrayLike,
    head_face_b: ArrayLike,
    *,
    z_hint: ArrayLike,
    x_hint: ArrayLike | None = None,
) -> Array:
    """F_t^S (thesis §5.3.2): ``(4, 4)`` pose of the roller press-point frame in the measurement frame.

    Args:
        press_point: ``(3,)`` the roller's press point [m].
        flange_points: ``(m >= 3, 3)`` probe points on the flange surface; z is its normal [m].
        head_face_a, head_face_b: ``(m >= 3, 3)`` probe points on the two planar faces of the head [m];
            x runs along their intersection line.
        z_hint: ``(3,)`` direction z should point to (out of the flange, towards the tool).
        x_hint: optional ``(3,)`` direction x should point to (sign of the edge; default: as computed).
    """
    o = as_array(press_point, "press_point", (3,))
    zf = fit_plane(flange_points, up=z_hint).normal
    na = fit_plane(head_face_a).normal
    nb = fit_plane(head_face_b).normal
    edge = np.cross(na, nb)
    if np.linalg.norm(edge) < 1e-6:
        raise InvalidInputError("head_face_a, head_face_b: the two faces are parallel, they have no edge")
    if x_hint is not None and np.dot(edge, as_array(x_hint, "x_hint", (3,))) < 0:
        edge = -edge
    return frame_from_axes(o, edge, zf)
