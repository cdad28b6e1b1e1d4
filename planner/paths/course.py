"""The :class:`Course` value object: one fiber course on a mandrel, with its surface (Darboux) frames.

A course is a polyline of ``N`` points on the mandrel in the mandrel frame [m], with per point
- ``s`` arclength [m] from the first point,
- ``tangents`` e1 (Eq. 6-10), ``normals`` e2 = outward surface normal (Eq. 6-11, the roller presses
  along -e2), ``binormals`` e3 = e2 x e1 (Eq. 6-12, the offset direction), orthonormal at every point,
- ``geodesic_curvature`` kappa_g [1/m], signed, > 0 when the course turns towards e3 (left, seen from
  the normal side), and ``normal_curvature`` kappa_n [1/m] (> 0 on convex surfaces),
- ``regions`` labels (branch of the Y-shape, rim/shell of the bowl, ...).

Curvatures are always computed from the points and normals by one discrete estimator (turning of the
unit chords, second order, exact for curves symmetric about the normal at a point such as helices), so
that the value that is reported is the value that a planner constrains.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics.transforms import make_T

from ..errors import PathError

if TYPE_CHECKING:  # pragma: no cover
    from ..mandrels.base import Mandrel

Array = NDArray[np.float64]

__all__ = ["Course", "discrete_curvatures", "point_curvature"]


def _unit(v: Array, name: str = "vector") -> Array:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n < 1e-300):
        i = int(np.argmin(n.reshape(-1)))
        raise PathError(f"{name}: zero-length vector at index {i}")
    return v / n


def point_curvature(p0: Sequence[float], p1: Sequence[float], p2: Sequence[float],
                    n1: Sequence[float], t1: Sequence[float] | None = None) -> tuple[float, float]:
    """(kappa_g, kappa_n) [1/m] at ``p1`` from its neighbours ``p0``, ``p2`` and the normal ``n1``.

    The estimator of :func:`discrete_curvatures` for one point (pure Python, used by the marchers).
    ``t1`` defaults to the tangential part of the chord p2 - p0.
    """
    ux, uy, uz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    vx, vy, vz = p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]
    lu = (ux * ux + uy * uy + uz * uz) ** 0.5
    lv = (vx * vx + vy * vy + vz * vz) ** 0.5
    dx, dy, dz = vx / lv - ux / lu, vy / lv - uy / lu, vz / lv - uz / lu
    nx, ny, nz = n1
    if t1 is None:
        cx, cy, cz = ux + vx, uy + vy, uz + vz
        cn = cx * nx + cy * ny + cz * nz
        cx, cy, cz = cx - cn * nx, cy - cn * ny, cz - cn * nz
        c = (cx * cx + cy * cy + cz * cz) ** 0.5
        tx, ty, tz = cx / c, cy / c, cz / c
    else:
        tx, ty, tz = t1
    ex, ey, ez = ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx
    f = 2.0 / (lu + lv)
    return f * (dx * ex + dy * ey + dz * ez), -f * (dx * nx + dy * ny + dz * nz)


def discrete_curvatures(points: Array, normals: Array, tangents: Array,
                        closed: bool = False) -> tuple[Array, Array]:
    """(kappa_g (N,), kappa_n (N,)) [1/m] of a polyline on a surface.

    With unit chords c1 = (p_i - p_{i-1}) / |.|, c2 = (p_{i+1} - p_i) / |.| and mean chord length l:
    ``kappa_g = (c2 - c1) . e3 / l``, ``kappa_n = -(c2 - c1) . n / l``. End points copy their neighbour
    (open courses). Second order on uniform samples.
    """
    N = len(points)
    kg, kn = np.zeros(N), np.zeros(N)
    if N < 3 and not closed:
        return kg, kn
    P = np.vstack([points[-1:], points, points[:1]]) if closed else points
    u = P[1:-1] - P[:-2]
    v = P[2:] - P[1:-1]
    lu = np.linalg.norm(u, axis=1)
    lv = np.linalg.norm(v, axis=1)
    if np.any(lu < 1e-300) or np.any(lv < 1e-300):
        raise PathError("course: two consecutive points coincide")
    d = v / lv[:, None] - u / lu[:, None]
    f = 2.0 / (lu + lv)
    if closed:
        n, t = normals, tangents
    else:
        n, t = normals[1:-1], tangents[1:-1]
    e3 = np.cross(n, t)
    g = f * np.einsum("ij,ij->i", d, e3)
    h = -f * np.einsum("ij,ij->i", d, n)
    if closed:
        return g, h
    kg[1:-1], kn[1:-1] = g, h
    kg[0], kg[-1], kn[0], kn[-1] = g[0], g[-1], h[0], h[-1]
    return kg, kn


@dataclass(frozen=True, eq=False)
class Course:
    """One fiber course (see the module docstring). Build it with :meth:`Course.build`."""

    s: Array
    """(N,) arclength [m], starting at 0."""
    points: Array
    """(N, 3) points on the mandrel, mandrel frame [m]."""
    tangents: Array
    """(N, 3) unit tangents e1 (the lengthwise direction)."""
    normals: Array
    """(N, 3) unit outward surface normals e2, orthogonal to the tangents."""
    regions: NDArray[np.str_]
    """(N,) region / branch labels."""
    name: str = ""
    closed: bool = False
    meta: Mapping[str, Any] = field(default_factory=dict)
    binormals: Array = field(init=False)
    """(N, 3) e3 = e2 x e1 (Eq. 6-12): the in-surface direction across the course (to its left)."""
    geodesic_curvature: Array = field(init=False)
    """(N,) signed geodesic curvature kappa_g [1/m]."""
    normal_curvature: Array = field(init=False)
    """(N,) normal curvature kappa_n [1/m] (> 0 convex)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "binormals", np.cross(self.normals, self.tangents))
        kg, kn = discrete_curvatures(self.points, self.normals, self.tangents, self.closed)
        object.__setattr__(self, "geodesic_curvature", kg)
        object.__setattr__(self, "normal_curvature", kn)
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))
        for a in (self.s, self.points, self.tangents, self.normals, self.regions, self.binormals, kg, kn):
            a.setflags(write=False)

    # ---- construction -----------------------------------------------------------------------------
    @classmethod
    def build(cls, points: ArrayLike, normals: ArrayLike, tangents: ArrayLike | None = None,
              s: ArrayLike | None = None, regions: ArrayLike | None = None, name: str = "",
              closed: bool = False, meta: Mapping[str, Any] | None = None) -> Course:
        """Validate and complete a course.

        ``normals`` are normalised; ``tangents`` (default: central chords) are made tangent and unit;
        ``s`` defaults to the cumulative chord length; ``regions`` to ``"surface"``.
        Raises :class:`PathError` naming the bad argument.
        """
        P = np.array(points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2:
            raise PathError(f"points: expected shape (N >= 2, 3), got {P.shape}")
        if not np.all(np.isfinite(P)):
            raise PathError("points: non-finite values")
        Nn = np.array(normals, dtype=float)
        if Nn.shape != P.shape or not np.all(np.isfinite(Nn)):
            raise PathError(f"normals: expected finite shape {P.shape}, got {Nn.shape}")
        Nn = _unit(Nn, "normals")
        chords = np.diff(P, axis=0)
        lens = np.linalg.norm(chords, axis=1)
        if np.any(lens < 1e-12):
            i = int(np.argmin(lens))
            raise PathError(f"points: points {i} and {i + 1} coincide")
        if tangents is None:
            T = np.empty_like(P)
            if closed:
                T[:] = np.roll(P, -1, axis=0) - np.roll(P, 1, axis=0)
            else:
                T[1:-1] = P[2:] - P[:-2]
                T[0], T[-1] = chords[0], chords[-1]
        else:
            T = np.array(tangents, dtype=float)
            if T.shape != P.shape or not np.all(np.isfinite(T)):
                raise PathError(f"tangents: expected finite shape {P.shape}, got {T.shape}")
        T = T - np.einsum("ij,ij->i", T, Nn)[:, None] * Nn
        T = _unit(T, "tangents (parallel to the normal)")
        if s is None:
            S = np.concatenate([[0.0], np.cumsum(lens)])
        else:
            S = np.array(s, dtype=float).reshape(-1)
            if S.shape != (len(P),) or not np.all(np.isfinite(S)) or np.any(np.diff(S) <= 0):
                raise PathError(f"s: expected {len(P)} strictly increasing values")
            S = S - S[0]
        R = (np.full(len(P), "surface") if regions is None else np.array(regions).astype(str).reshape(-1))
        if R.shape != (len(P),):
            raise PathError(f"regions: expected {len(P)} labels, got {R.shape}")
        return cls(S, P, T, Nn, R, name=name, closed=closed, meta=dict(meta or {}))

    # ---- properties -------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.s)

    @property
    def length(self) -> float:
        """Arclength [m] (of the whole loop, closing chord included, for a closed course)."""
        if self.closed:
            return float(self.s[-1] + np.linalg.norm(self.points[0] - self.points[-1]))
        return float(self.s[-1])

    @property
    def lengthwise(self) -> Array:
        """(N, 3) the lengthwise (fibre) direction: the unit tangent e1."""
        return self.tangents

    def frames(self) -> Array:
        """(N, 4, 4) ``T_mandrel_roller``: z = -normal (into the surface), x = tangent, y = z x x, origin at
        the point [m]."""
        z = -self.normals
        x = self.tangents
        y = np.cross(z, x)
        R = np.stack([x, y, z], axis=2)
        return make_T(R, self.points)

    def weights(self) -> Array:
        """(N,) arclength attributed to each point [m] (trapezoid rule); sums to the length."""
        d = np.diff(self.s)
        w = np.zeros(len(self.s))
        w[:-1] += 0.5 * d
        w[1:] += 0.5 * d
        return w

    def max_abs_geodesic_curvature(self) -> float:
        """max |kappa_g| [1/m]."""
        return float(np.max(np.abs(self.geodesic_curvature)))

    def over_limit_fraction(self, limit: float) -> float:
        """Fraction of the length where |kappa_g| > ``limit`` [1/m]."""
        w = self.weights()
        tot = float(w.sum())
        return float(w[np.abs(self.geodesic_curvature) > limit].sum() / tot) if tot > 0 else 0.0

    # ---- operations -------------------------------------------------------------------------------
    def _take(self, idx: NDArray[np.int_], name: str | None = None, **meta: Any) -> Course:
        m = dict(self.meta)
        m.update(meta)
        return Course.build(
            self.points[idx],
            self.normals[idx],
            self.tangents[idx],
            self.s[idx] - self.s[idx[0]],
            self.regions[idx],
            name=self.name if name is None else name,
            meta=m,
        )

    def segment(self, i0: int, i1: int, name: str | None = None) -> Course:
        """Points ``i0 .. i1`` (inclusive) as a new course (s restarts at 0; ``meta['s_offset']``)."""
        if not (0 <= i0 < i1 < len(self)):
            raise PathError(f"segment: need 0 <= i0 < i1 < {len(self)}, got {i0}, {i1}")
        return self._take(np.arange(i0, i1 + 1), name, s_offset=float(self.s[i0]))

    def split(self, keep: ArrayLike, min_points: int = 2, min_length: float = 0.0) -> list[Course]:
        """Contiguous runs of ``keep (N,)`` True as courses (tow cut where it goes False, restart after)."""
        k = np.asarray(keep, dtype=bool).reshape(-1)
        if k.shape != (len(self),):
            raise PathError(f"keep: expected {len(self)} booleans, got {k.shape}")
        out: list[Course] = []
        edges = np.flatnonzero(np.diff(np.concatenate([[0], k.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            if b - a >= max(2, min_points) and self.s[b - 1] - self.s[a] >= min_length:
                out.append(
                    self.segment(
                        int(a),
                        int(b - 1),
                        name=f"{self.name}" if len(edges) == 2 else f"{self.name}.{len(out)}",
                    )
                )
        return out

    def reversed(self) -> Course:
        """The same course run backwards (tangents flipped)."""
        i = np.arange(len(self))[::-1]
        return Course.build(
            self.points[i],
            self.normals[i],
            -self.tangents[i],
            self.s[-1] - self.s[i],
            self.regions[i],
            name=self.name,
            closed=self.closed,
            meta=dict(self.meta),
        )

    def resample(self, step: float, mandrel: Mandrel | None = None) -> Course:
        """Course at a fixed arclength ``step`` [m] (last step shorter): cubic Hermite positions from the
        tangents; projected onto ``mandrel`` (exact normals and regions) when given."""
        from scipy.interpolate import CubicHermiteSpline

        if not (np.isfinite(step) and step > 0):
            raise PathError(f"step: must be > 0 [m], got {step!r}")
        L = self.length
        n = max(1, int(np.ceil(L / step - 1e-9)))
        s_new = np.minimum(np.arange(n + 1) * step, L)
        s_new = np.unique(s_new)
        sp = CubicHermiteSpline(self.s, self.points, self.tangents, axis=0)
        P = sp(s_new)
        T = sp(s_new, 1)
        if mandrel is not None:
            pr = mandrel.project(P)
            P, Nn = pr.points, pr.normals
            R = mandrel.region(P)
        else:
            j = np.clip(np.searchsorted(self.s, s_new), 1, len(self.s) - 1)
            a = (s_new - self.s[j - 1]) / (self.s[j] - self.s[j - 1])
            Nn = (1 - a)[:, None] * self.normals[j - 1] + a[:, None] * self.normals[j]
            R = np.where(a < 0.5, self.regions[j - 1], self.regions[j])
        return Course.build(P, Nn, T, None, R, name=self.name, closed=self.closed, meta=dict(self.meta))

    @staticmethod
    def join(parts: Iterable[Course], name: str = "", meta: Mapping[str, Any] | None = None) -> Course:
        """Concatenate courses end to start (a shared end point is kept once)."""
        parts = list(parts)
        if not parts:
            raise PathError("join: no courses")
        P, Nn, T, R = [parts[0].points], [parts[0].normals], [parts[0].tangents], [parts[0].regions]
        for c in parts[1:]:
            k = 1 if np.linalg.norm(c.points[0] - P[-1][-1]) < 1e-12 else 0
            P.append(c.points[k:])
            Nn.append(c.normals[k:])
            T.append(c.tangents[k:])
            R.append(c.regions[k:])
        return Course.build(
            np.concatenate(P),
            np.concatenate(Nn),
            np.concatenate(T),
            None,
            np.concatenate(R),
            name=name or parts[0].name,
            meta=dict(meta or parts[0].meta),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready arrays (lists) of the course [m]."""
        return {
            "name": self.name,
            "closed": self.closed,
            "s": self.s.tolist(),
            "points": self.points.tolist(),
            "tangents": self.tangents.tolist(),
            "normals": self.normals.tolist(),
            "regions": self.regions.tolist(),
            "meta": {k: v for k, v in self.meta.items() if isinstance(v, (int, float, str, bool))},
        }

    def __repr__(self) -> str:
        return (
            f"Course({self.name!r}, N={len(self)}, length={self.length:.4f} m, "
            f"max|kg|={self.max_abs_geodesic_curvature():.3g} 1/m)"
        )
