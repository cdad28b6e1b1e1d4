"""Shared stepping machinery of the path planners (pure-Python floats for speed).

The Fig. 6.4 step is: direction d towards the reference (projected on the tangent plane), rotate it by
psi about the normal n to get t, translate P_i along t, project onto the surface along -n. ``rk4_step``
applies that same step as the stages of a classical Runge-Kutta scheme (each stage point projected),
which integrates the direction field to fourth order; ``euler_step`` is the literal first-order step
(used on meshes, where higher order buys nothing).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from kinematics.transforms import as_array

from ..errors import PathError

if TYPE_CHECKING:
    from ..mandrels.base import Mandrel, _Kernel

Vec = tuple[float, float, float]
Point6 = tuple[float, float, float, float, float, float]
Proj = Callable[[float, float, float], Point6]
Step = tuple[Point6, Vec, Vec]
"""A step's (projected point and normal, field at the start point, point before projection)."""
Field = Callable[[float, float, float], Vec]


class DegenerateReference(Exception):
    """The reference direction is parallel to the surface normal (no tangent direction)."""


def surface_start(
    mandrel: Mandrel, start: ArrayLike, name: str = "start", tol: float = 1e-5
) -> tuple[np.ndarray, np.ndarray]:
    """Foot point (3,) and normal (3,) of ``start``; :class:`PathError` if it is off the surface/domain."""
    try:
        p = as_array(start, name, (3,)).reshape(3)
    except ValueError as exc:
        raise PathError(str(exc)) from None
    sp = mandrel.project(p[None])
    d = float(abs(sp.distance[0]))
    if d > tol:
        raise PathError(f"{name}: point {p.tolist()} is {d:.4g} m off the surface (tolerance {tol:g} m); "
                        "use mandrel.project() to put it on the surface")
    foot = sp.points[0]
    m = float(mandrel.margin(foot[None])[0])
    if m < -tol:
        raise PathError(f"{name}: point {p.tolist()} is {-m:.4g} m outside the mandrel's domain")
    return foot, sp.normals[0]


def unit_tangent(direction: ArrayLike, normal: np.ndarray, name: str = "direction") -> np.ndarray:
    """Tangential part of ``direction`` at a point of normal ``normal``, unit; PathError if zero."""
    try:
        d = as_array(direction, name, (3,)).reshape(3)
    except ValueError as exc:
        raise PathError(str(exc)) from None
    nd = float(np.linalg.norm(d))
    if nd < 1e-12:
        raise PathError(f"{name}: zero vector")
    t = d - np.dot(d, normal) * normal
    nt = float(np.linalg.norm(t))
    if nt < 1e-9 * nd:
        raise PathError(f"{name}: {d.tolist()} is parallel to the surface normal (no tangent direction)")
    return t / nt


def angle_field(proj: Proj, ref_at: Callable[[float, float, float], Vec], angle: float) -> Field:
    """Unit field t(p): reference at p projected on the tangent plane, rotated by ``angle`` about n."""
    c, s = math.cos(angle), math.sin(angle)

    def f(x: float, y: float, z: float) -> Vec:
        px, py, pz, nx, ny, nz = proj(x, y, z)
        ax, ay, az = ref_at(px, py, pz)
        dn = ax * nx + ay * ny + az * nz
        dx, dy, dz = ax - dn * nx, ay - dn * ny, az - dn * nz
        m = math.sqrt(dx * dx + dy * dy + dz * dz)
        if m < 1e-9:
            raise DegenerateReference((px, py, pz))
        dx, dy, dz = dx / m, dy / m, dz / m
        cx, cy, cz = ny * dz - nz * dy, nz * dx - nx * dz, nx * dy - ny * dx
        return (c * dx + s * cx, c * dy + s * cy, c * dz + s * cz)

    return f


def fixed_angle_field(proj: Proj, a: Vec, angle: float) -> Field:
    """:func:`angle_field` with the fixed reference vector ``a``."""
    return angle_field(proj, lambda x, y, z: a, angle)


def rk4_step(proj: Proj, f: Field, x: float, y: float, z: float, h: float) -> Step:
    """One projected RK4 step of length h along field f from surface point (x, y, z).

    Returns ((px, py, pz, nx, ny, nz) of the new point, k1 = f at the start point, the point before
    the final projection (for the domain test)).
    """
    k1 = f(x, y, z)
    a = 0.5 * h
    k2 = f(x + a * k1[0], y + a * k1[1], z + a * k1[2])
    k3 = f(x + a * k2[0], y + a * k2[1], z + a * k2[2])
    k4 = f(x + h * k3[0], y + h * k3[1], z + h * k3[2])
    b = h / 6.0
    raw = (x + b * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
           y + b * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
           z + b * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]))
    return proj(*raw), k1, raw


def euler_step(proj: Proj, f: Field, x: float, y: float, z: float, h: float) -> Step:
    """The literal Fig. 6.4 step: translate along t by h, project. Same return as :func:`rk4_step`."""
    k1 = f(x, y, z)
    raw = (x + h * k1[0], y + h * k1[1], z + h * k1[2])
    return proj(*raw), k1, raw


def boundary_fraction(margin: Callable[[float, float, float], float], step: Callable[[float], tuple],
                      m0: float) -> float:
    """Fraction lambda in (0, 1] of a step at which the domain margin reaches 0 (margin(step(1)) < 0)."""
    from scipy.optimize import brentq

    def g(lam: float) -> float:
        q = step(lam)[2]
        return margin(q[0], q[1], q[2])

    if m0 <= 0.0:
        return 0.0
    return float(brentq(g, 0.0, 1.0, xtol=1e-14, rtol=1e-14, maxiter=100))


class MarchResult:
    """Lists of points, normals, tangents and arclengths, and why the march stopped."""

    __slots__ = ("N", "P", "S", "T", "closed", "reason")

    def __init__(self) -> None:
        self.P: list[tuple[float, ...]] = []  # 3-tuples
        self.N: list[tuple[float, ...]] = []
        self.T: list[tuple[float, ...]] = []
        self.S: list[float] = []
        self.reason = "length"
        self.closed = False


def march_field(kernel: _Kernel, f: Field, p0: np.ndarray, h: float, max_len: float, order: int = 4,
                stop_at_boundary: bool = True, close_loops: bool = True) -> MarchResult:
    """March along the unit field ``f`` from surface point ``p0`` (Fig. 6.4), RK4 (order 4) or Euler.

    Stops at ``max_len`` [m], on the domain boundary (the last point is on it), when the course closes
    on itself (the last point is then the one before the start), or when the reference degenerates.
    """
    proj, margin = kernel.project, kernel.margin
    stepper = rk4_step if order == 4 else euler_step
    out = MarchResult()
    q0 = proj(float(p0[0]), float(p0[1]), float(p0[2]))
    x, y, z = q0[0], q0[1], q0[2]
    out.P.append((x, y, z))
    out.N.append(q0[3:])
    s = 0.0
    out.S.append(0.0)
    t0: Vec | None = None
    nmax = int(math.ceil(max_len / h)) + 2
    for _ in range(nmax):
        hh = min(h, max_len - s)
        if hh <= 1e-12:
            out.reason = "length"
            break
        try:
            q, k1, raw = stepper(proj, f, x, y, z, hh)
        except DegenerateReference:
            out.reason = "degenerate_reference"
            break
        out.T.append(k1)
        if t0 is None:
            t0 = k1
        if stop_at_boundary:
            m = margin(raw[0], raw[1], raw[2])
            if m < 0.0:
                m0 = margin(x, y, z)

                def part_step(l: float, x: float = x, y: float = y, z: float = z, hh: float = hh) -> Step:
                    return stepper(proj, f, x, y, z, l * hh)

                lam = boundary_fraction(margin, part_step, m0)
                if lam * hh > 1e-9:
                    q = stepper(proj, f, x, y, z, lam * hh)[0]
                    x, y, z = q[0], q[1], q[2]
                    s += lam * hh
                    out.P.append((x, y, z))
                    out.N.append(q[3:])
                    out.S.append(s)
                else:
                    out.T.pop()
                out.reason = "boundary"
                break
        if close_loops and t0 is not None and s > 3 * h:  # t0 is set after the first step
            dx, dy, dz = q[0] - p0[0], q[1] - p0[1], q[2] - p0[2]
            back = (x - p0[0]) * t0[0] + (y - p0[1]) * t0[1] + (z - p0[2]) * t0[2] < 0.0
            if (back and dx * dx + dy * dy + dz * dz < (2 * h) ** 2
                    and dx * t0[0] + dy * t0[1] + dz * t0[2] >= 0.0):
                out.T.pop()
                out.reason = "closed"
                out.closed = True
                break
        x, y, z = q[0], q[1], q[2]
        s += hh
        out.P.append((x, y, z))
        out.N.append(q[3:])
        out.S.append(s)
    # tangent at the last point
    if len(out.T) < len(out.P):
        try:
            out.T.append(f(x, y, z))
        except DegenerateReference:
            out.T.append(out.T[-1] if out.T else (0.0, 0.0, 0.0))
    return out


def uniform_resample(mandrel: Mandrel, S: np.ndarray, P: np.ndarray, T: np.ndarray, h: float, closed: bool,
                     tangent_at: Field | None = None):
    """Resample a marched polyline at equal arclength steps (<= h) with a cubic Hermite interpolant of
    (points, unit tangents), projected onto the mandrel. Equal steps keep the curvature estimator of
    :class:`~planner.paths.course.Course` second order (and exact on helices) up to the last point.

    Returns (S, P, N, T); T from ``tangent_at`` when given, else the interpolant's derivative.
    """
    from scipy.interpolate import CubicHermiteSpline

    if closed:
        gap = float(np.linalg.norm(P[0] - P[-1]))
        S = np.concatenate([S, [S[-1] + gap]])
        P = np.vstack([P, P[:1]])
        T = np.vstack([T, T[:1]])
    L = float(S[-1])
    n = max(1, int(math.ceil(L / h - 1e-9)))
    s_new = np.linspace(0.0, L, n + 1)
    if closed:
        s_new = s_new[:-1]
    sp = CubicHermiteSpline(S, P, T, axis=0)
    pr = mandrel.project(sp(s_new))
    Pn, Nn = pr.points, pr.normals
    if tangent_at is not None:
        try:
            Tn = np.array([tangent_at(*p) for p in Pn])
        except DegenerateReference:
            Tn = sp(s_new, 1)
    else:
        Tn = sp(s_new, 1)
    return s_new, Pn, Nn, Tn


def march_geodesic(kernel: _Kernel, p0: np.ndarray, t0: np.ndarray, h: float, max_len: float,
                   stop_at_boundary: bool = True) -> MarchResult:
    """Fixed-step projected RK4 of the geodesic equation x' = t, t' = -(t^T S t) n (pure Python);
    the fast internal geodesic used to extend courses (the public :func:`geodesic` uses DOP853)."""
    pkn, margin, proj = kernel.project_kn, kernel.margin, kernel.project
    out = MarchResult()
    q = proj(float(p0[0]), float(p0[1]), float(p0[2]))
    x = [q[0], q[1], q[2]]
    t = [float(t0[0]), float(t0[1]), float(t0[2])]
    out.P.append(tuple(x))
    out.N.append(q[3:])
    out.T.append(tuple(t))
    out.S.append(0.0)

    def acc(px: float, py: float, pz: float, tx: float, ty: float, tz: float) -> Vec:
        r = pkn(px, py, pz, tx, ty, tz)
        a = -r[6] * (tx * tx + ty * ty + tz * tz)
        return a * r[3], a * r[4], a * r[5]

    s = 0.0
    for _ in range(int(math.ceil(max_len / h)) + 2):
        hh = min(h, max_len - s)
        if hh <= 1e-12:
            break

        def stepf(
            l: float, x: tuple[float, ...] = tuple(x), t: tuple[float, ...] = tuple(t)
        ) -> tuple[Point6, tuple[float, ...], tuple[float, ...]]:
            a1 = acc(*x, *t)
            x2 = [x[i] + 0.5 * l * t[i] for i in range(3)]
            t2 = [t[i] + 0.5 * l * a1[i] for i in range(3)]
            a2 = acc(*x2, *t2)
            x3 = [x[i] + 0.5 * l * t2[i] for i in range(3)]
            t3 = [t[i] + 0.5 * l * a2[i] for i in range(3)]
            a3 = acc(*x3, *t3)
            x4 = [x[i] + l * t3[i] for i in range(3)]
            t4 = [t[i] + l * a3[i] for i in range(3)]
            a4 = acc(*x4, *t4)
            raw = tuple(x[i] + l / 6 * (t[i] + 2 * t2[i] + 2 * t3[i] + t4[i]) for i in range(3))
            tn = [t[i] + l / 6 * (a1[i] + 2 * a2[i] + 2 * a3[i] + a4[i]) for i in range(3)]
            qq = proj(*raw)
            d = tn[0] * qq[3] + tn[1] * qq[4] + tn[2] * qq[5]
            tn = [tn[i] - d * qq[3 + i] for i in range(3)]
            m = math.sqrt(tn[0] ** 2 + tn[1] ** 2 + tn[2] ** 2)
            return qq, tuple(v / m for v in tn), raw

        q, tn, raw = stepf(hh)
        if stop_at_boundary and margin(*raw) < 0.0:

            def part_stepf(l: float, hh: float = hh) -> tuple[Point6, tuple[float, ...], tuple[float, ...]]:
                return stepf(l * hh)

            lam = boundary_fraction(margin, part_stepf, margin(*x))
            if lam * hh > 1e-9:
                q, tn, raw = stepf(lam * hh)
                s += lam * hh
                out.P.append(q[:3])
                out.N.append(q[3:])
                out.T.append(tn)
                out.S.append(s)
            out.reason = "boundary"
            break
        s += hh
        x, t = list(q[:3]), list(tn)
        out.P.append(q[:3])
        out.N.append(q[3:])
        out.T.append(tn)
        out.S.append(s)
    return out
