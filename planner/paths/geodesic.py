"""Geodesic courses (zero geodesic curvature) and batched geodesic shooting (for course offsets).

On exact surfaces the geodesic equation ``x' = t, t' = -(t^T S t) n`` (S the shape operator, n the
outward normal at the projection of x) is integrated by scipy's DOP853 (rtol 1e-11) with the domain
boundary as a terminal event, and sampled at equal arclength steps. On meshes the exact polyhedral
geodesic ("straightest" path, unfolded across edges) comes from potpourri3d's ``GeodesicTracer``
(:meth:`MeshMandrel.trace_geodesic`: the launch direction turned into the start face at its full length, so a
geodesic is as long as asked and ``meta["stop"]`` is ``"boundary"`` only where it reached the mesh boundary).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import PathError
from ..mandrels.base import Mandrel
from ..mandrels.mesh import MeshMandrel
from ._march import surface_start, unit_tangent
from .constant_angle import _check_length, _check_step
from .course import Course

__all__ = ["ShootResult", "geodesic", "shoot"]

Array = NDArray[np.float64]


def geodesic(mandrel: Mandrel, start: ArrayLike, direction: ArrayLike, length: float | None = None, *,
             step: float = 1e-3, rtol: float = 1e-11, name: str = "") -> Course:
    """Geodesic from ``start`` (3,) [m] along ``direction`` (3,) (its tangential part), at most
    ``length`` [m] (default: to the boundary, capped), sampled every ``step`` [m] (equal steps).

    Raises :class:`PathError` for a start off the surface, a zero or normal direction.
    """
    h = _check_step(step)
    L = _check_length(length)
    p0, n0 = surface_start(mandrel, start)
    t0 = unit_tangent(direction, n0)
    if isinstance(mandrel, MeshMandrel):
        return _mesh_geodesic(mandrel, p0, t0, L, h, name)
    from scipy.integrate import solve_ivp

    kern = mandrel.kernel()

    def rhs(s: float, y: Array) -> Array:
        q = kern.project_kn(y[0], y[1], y[2], y[3], y[4], y[5])
        tt = y[3] * y[3] + y[4] * y[4] + y[5] * y[5]
        a = -q[6] * tt
        return np.array([y[3], y[4], y[5], a * q[3], a * q[4], a * q[5]])

    events = []
    if np.isfinite(mandrel.margin(p0[None])[0]):
        def hit(s: float, y: Array) -> float:
            return kern.margin(y[0], y[1], y[2]) if s > 0 else 1.0
        hit.terminal = True  # type: ignore[attr-defined]
        hit.direction = -1  # type: ignore[attr-defined]
        events.append(hit)
    sol = solve_ivp(rhs, (0.0, L), np.concatenate([p0, t0]), method="DOP853", rtol=rtol,
                    atol=rtol * 1e-2, dense_output=True, events=events or None,
                    max_step=max(0.05, 20 * h))
    if sol.status < 0:  # pragma: no cover - integrator failure
        raise PathError(f"geodesic: integration failed ({sol.message})")
    s_end = float(sol.t[-1])
    stop = "boundary" if sol.status == 1 else "length"
    if s_end <= 1e-9:
        raise PathError(f"direction: the geodesic leaves the domain at the start {p0.tolist()}")
    n = max(1, int(math.ceil(s_end / h - 1e-9)))
    s = np.linspace(0.0, s_end, n + 1)
    Y = sol.sol(s).T
    sp = mandrel.project(Y[:, :3])
    return Course.build(sp.points, sp.normals, Y[:, 3:], s, mandrel.region(sp.points), name=name,
                        meta={"kind": "geodesic", "stop": stop, "step": h})


def _resample_polyline(P: Array, h: float) -> tuple[Array, Array]:
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-12])
    P = P[keep]
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    S = np.concatenate([[0.0], np.cumsum(seg)])
    L = float(S[-1])
    n = max(1, int(math.ceil(L / h - 1e-9)))
    s = np.linspace(0.0, L, n + 1)
    Q = np.stack([np.interp(s, S, P[:, k]) for k in range(3)], axis=1)
    return s, Q


def _mesh_geodesic(m: MeshMandrel, p0: Array, t0: Array, L: float, h: float, name: str) -> Course:
    path = m.trace_geodesic(p0, t0 * L)
    if len(path) < 2:
        raise PathError(f"direction: the geodesic leaves the mesh at the start {p0.tolist()}")
    total = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    s, Q = _resample_polyline(path, h)
    sp = m.project(Q)
    if total >= L * (1 - 1e-9):
        stop = "length"
    elif m.margin(path[-1:])[0] <= 1e-9:
        stop = "boundary"
    else:  # pragma: no cover - the tracer stalled away from the boundary after its restarts
        stop = "stalled"
    return Course.build(sp.points, sp.normals, None, s, m.region(sp.points), name=name,
                        meta={"kind": "geodesic", "stop": stop, "step": h})


class ShootResult(NamedTuple):
    """End points of geodesics shot from many points at once."""

    points: Array
    """(N, 3) end points on the surface [m]."""
    normals: Array
    """(N, 3) unit normals there."""
    tangents: Array
    """(N, 3) unit tangents of the geodesics at their ends."""
    valid: NDArray[np.bool_]
    """(N,) False where the geodesic left the domain before reaching ``distance``."""


def shoot(mandrel: Mandrel, points: ArrayLike, directions: ArrayLike, distance: float,
          n_steps: int | None = None) -> ShootResult:
    """Follow the geodesics from ``points (N, 3)`` along the tangential part of ``directions (N, 3)``
    for ``distance`` [m] (batched projected RK4 on exact surfaces, potpourri3d on meshes)."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    D = np.asarray(directions, dtype=float).reshape(-1, 3)
    if D.shape != P.shape:
        raise PathError(f"directions: expected shape {P.shape}, got {D.shape}")
    if not (np.isfinite(distance) and distance > 0):
        raise PathError(f"distance: must be > 0 [m], got {distance!r}")
    if isinstance(mandrel, MeshMandrel):
        return _mesh_shoot(mandrel, P, D, float(distance))
    sp = mandrel.project(P)
    t = D - np.einsum("ij,ij->i", D, sp.normals)[:, None] * sp.normals
    nt = np.linalg.norm(t, axis=1, keepdims=True)
    if np.any(nt < 1e-12):
        i = int(np.argmin(nt))
        raise PathError(f"directions: zero tangential part at index {i}")
    t = t / nt
    x = sp.points
    n = int(n_steps) if n_steps else max(3, int(math.ceil(distance / 0.008)))
    h = float(distance) / n
    valid = np.ones(len(P), dtype=bool)

    def acc(x: Array, t: Array) -> tuple[Array, Array]:
        q, kn = mandrel.normal_curvature(x, t)
        tt = np.einsum("ij,ij->i", t, t)
        return t, -(kn * tt)[:, None] * q.normals

    for _ in range(n):
        k1x, k1t = acc(x, t)
        k2x, k2t = acc(x + 0.5 * h * k1x, t + 0.5 * h * k1t)
        k3x, k3t = acc(x + 0.5 * h * k2x, t + 0.5 * h * k2t)
        k4x, k4t = acc(x + h * k3x, t + h * k3t)
        xr = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        tr = t + h / 6 * (k1t + 2 * k2t + 2 * k3t + k4t)
        valid &= mandrel.margin(xr) >= -1e-9
        sp = mandrel.project(xr)
        x = sp.points
        t = tr - np.einsum("ij,ij->i", tr, sp.normals)[:, None] * sp.normals
        t = t / np.linalg.norm(t, axis=1, keepdims=True)
    return ShootResult(x, sp.normals, t, valid)


def _mesh_shoot(m: MeshMandrel, P: Array, D: Array, distance: float) -> ShootResult:
    out = np.empty_like(P)
    tang = np.empty_like(P)
    valid = np.ones(len(P), dtype=bool)
    sp0 = m.project(P)
    foot, face, bary = m.locate(P)
    for i in range(len(P)):
        d = D[i] - np.dot(D[i], sp0.normals[i]) * sp0.normals[i]
        nd = np.linalg.norm(d)
        if nd < 1e-12:
            raise PathError(f"directions: zero tangential part at index {i}")
        path = m.trace_geodesic(P[i], d / nd * distance, located=(foot[i], int(face[i]), bary[i]))
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        out[i] = path[-1]
        k = np.flatnonzero(seg > 1e-12)
        tang[i] = (path[k[-1] + 1] - path[k[-1]]) / seg[k[-1]] if len(k) else d / nd
        valid[i] = seg.sum() >= distance * (1 - 1e-9)
    sp = m.project(out)
    return ShootResult(sp.points, sp.normals, tang, valid)
