"""Surface-plane intersection courses (thesis Eq. 6-8, 6-9).

The reference plane contains the major axis K through the point X and a second direction P:
its normal is ``[a, b, c] = K x P`` and ``d = -X . [a, b, c]`` (Eq. 6-8). The course is the curve
``f = a x + b y + c z + d = 0`` on the surface (Eq. 6-9), solved here in 3D: a predictor step along the
intersection tangent ``m x n`` and a Newton corrector onto both the surface and the plane (minimum-norm
correction in span(n, m)), to 1e-12 m. It is traced both ways from the start point, to the domain
boundary or until it closes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from kinematics.transforms import as_array

from ..errors import PathError
from ..mandrels.base import Mandrel
from ._march import uniform_resample
from .constant_angle import _check_length, _check_step
from .course import Course

__all__ = ["plane_intersection", "reference_plane"]


def reference_plane(point: ArrayLike, axis: ArrayLike, direction: ArrayLike) -> tuple[np.ndarray, float]:
    """Eq. 6-8: unit normal ``[a, b, c] = K x P`` (normalised) and offset d of the plane through X.

    Raises :class:`PathError` if K and P are parallel or zero.
    """
    try:
        X = as_array(point, "point", (3,)).reshape(3)
        K = as_array(axis, "axis", (3,)).reshape(3)
        P = as_array(direction, "direction", (3,)).reshape(3)
    except ValueError as exc:
        raise PathError(str(exc)) from None
    abc = np.cross(K, P)
    nrm = float(np.linalg.norm(abc))
    if nrm < 1e-12 * max(1e-300, float(np.linalg.norm(K) * np.linalg.norm(P))) or nrm == 0.0:
        raise PathError(f"axis, direction: must be non-zero and not parallel, got {K.tolist()}, {P.tolist()}")
    abc = abc / nrm
    return abc, float(-X @ abc)


def _correct(mandrel: Mandrel, x: np.ndarray, m: np.ndarray, d: float, tol: float = 1e-13):
    """Newton: the point on surface and plane nearest to ``x``; returns (point, normal) or raises."""
    for _ in range(200):
        sp = mandrel.project(x[None])
        n = sp.normals[0]
        x = sp.points[0]  # on the surface
        fp = float(m @ x + d)
        if abs(fp) < tol:
            return x, n
        # minimum-norm step keeping the surface (first order) and zeroing the plane residual
        u = m - (m @ n) * n
        uu = float(u @ u)
        if uu < 0.25:  # nearly tangent here: alternate projections (plane, surface) instead
            x = x - fp * m
            continue
        x = x - fp * u / uu
    raise PathError(f"plane: corrector did not converge near {x.tolist()}")


def plane_intersection(
    mandrel: Mandrel,
    point: ArrayLike,
    axis: ArrayLike | None,
    direction: ArrayLike | None = None,
    *,
    normal: ArrayLike | None = None,
    start: ArrayLike | None = None,
    step: float = 1e-3,
    length: float | None = None,
    name: str = "",
) -> Course:
    """Intersection of the mandrel with the plane through ``point`` X containing ``axis`` K and
    ``direction`` P (Eq. 6-8) -- or with plane normal ``normal`` through X.

    ``start`` (default: the projection of X) is moved onto the intersection first. The curve is traced
    in the direction ``m x n`` at the start, then backwards, joined, and sampled at equal steps <= ``step``.
    Every point lies on the surface and the plane to ~1e-12 m.
    """
    h = _check_step(step)
    L = _check_length(length)
    if normal is not None:
        try:
            m = as_array(normal, "normal", (3,)).reshape(3)
            X = as_array(point, "point", (3,)).reshape(3)
        except ValueError as exc:
            raise PathError(str(exc)) from None
        nm = float(np.linalg.norm(m))
        if nm < 1e-12:
            raise PathError("normal: zero vector")
        m = m / nm
        d = float(-X @ m)
    else:
        if direction is None or axis is None:
            raise PathError("axis and direction: needed (or give normal=)")
        m, d = reference_plane(point, axis, direction)
    x0 = np.asarray(point if start is None else start, dtype=float).reshape(3)
    if not np.all(np.isfinite(x0)):
        raise PathError("start: non-finite")
    p0, n0 = _correct(mandrel, x0, m, d)
    if mandrel.margin(p0[None])[0] < -1e-9:
        raise PathError(f"start: the intersection point {p0.tolist()} is outside the domain")
    t0 = np.cross(m, n0)
    t0 /= np.linalg.norm(t0)

    def trace(sign: float) -> tuple[list, list, list, str]:
        P, N, T = [p0], [n0], [sign * t0]
        x, t = p0, sign * t0
        s = 0.0
        reason = "length"
        while s < L - 1e-12:
            hh = min(h, L - s)
            xp = x + hh * t
            try:
                xn, nn = _correct(mandrel, xp, m, d)
            except PathError:
                reason = "tangent_plane"
                break
            if mandrel.margin(xp[None])[0] < 0.0 or mandrel.margin(xn[None])[0] < 0.0:
                # bisect the step length onto the boundary
                lo, hi = 0.0, hh
                for _ in range(60):
                    mid = 0.5 * (lo + hi)
                    xm, _ = _correct(mandrel, x + mid * t, m, d)
                    if mandrel.margin(xm[None])[0] >= 0.0:
                        lo = mid
                    else:
                        hi = mid
                if lo > 1e-9:
                    xn, nn = _correct(mandrel, x + lo * t, m, d)
                    P.append(xn)
                    N.append(nn)
                    T.append(_tangent(m, nn, t))
                reason = "boundary"
                break
            tn = _tangent(m, nn, t)
            s += float(np.linalg.norm(xn - x))
            # closed: back near the start, having gone around
            if (
                s > 4 * h
                and np.linalg.norm(xn - p0) < 1.5 * h
                and (xn - p0) @ t0 * sign >= 0 > (x - p0) @ t0 * sign
            ):
                reason = "closed"
                break
            P.append(xn)
            N.append(nn)
            T.append(tn)
            x, t = xn, tn
        return P, N, T, reason

    Pf, Nf, Tf, rf = trace(1.0)
    closed = rf == "closed"
    if not closed and rf != "length":
        Pb, Nb, Tb, rb = trace(-1.0)
        Pl = Pb[:0:-1] + Pf
        Nl = Nb[:0:-1] + Nf
        Tl = [-t for t in Tb[:0:-1]] + Tf
    else:
        Pl, Nl, Tl, rb = Pf, Nf, Tf, rf
    P, N, T = np.array(Pl), np.array(Nl), np.array(Tl)
    if len(P) < 2:
        raise PathError("plane: the intersection through the start has no extent inside the domain")
    S = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    S, P, N, T = uniform_resample(mandrel, S, P, T, h, closed)
    # polish: resampled points back onto the plane and surface
    PN = [_correct(mandrel, p, m, d) for p in P]
    P = np.array([a for a, _ in PN])
    N = np.array([b for _, b in PN])
    T = np.array([_tangent(m, nn, t) for nn, t in zip(N, T)])
    return Course.build(
        P,
        N,
        T,
        None,
        mandrel.region(P),
        name=name,
        closed=closed,
        meta={
            "kind": "plane_intersection",
            "stop": f"{rb}|{rf}",
            "step": h,
            "plane_normal": tuple(float(v) for v in m),
            "plane_d": d,
        },
    )


def _tangent(m: np.ndarray, n: np.ndarray, t_prev: np.ndarray) -> np.ndarray:
    t = np.cross(m, n)
    nt = float(np.linalg.norm(t))
    if nt < 1e-12:
        return t_prev
    t /= nt
    return t if t @ t_prev >= 0 else -t
