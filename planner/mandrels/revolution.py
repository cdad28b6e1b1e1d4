"""Surfaces of revolution about the mandrel z axis, defined by a profile of lines and circular arcs.

The profile lives in the half-plane (rho, z), rho >= 0, and is parameterised by its arclength v. It is
traversed so that the outward normal is the tangent turned clockwise: ``n = (tau_z, -tau_rho)``.
The closest point of a query in 3D is the closest point of its (rho, z) on the profile, turned to the
query's azimuth: exact, no iteration. Curvatures: meridian ``k_m`` = the profile's signed curvature
(+1/a for an arc bulging outward), parallel ``k_p = n_rho / rho`` (Meusnier); directions = meridian and
azimuth. Cylinder, cone, sphere, torus and bowl are thin subclasses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import MandrelError
from .base import Array, Mandrel, PrincipalCurvatures, SurfacePoint, _Kernel, as_points

if TYPE_CHECKING:  # pragma: no cover
    import trimesh

__all__ = ["ProfileArc", "ProfileLine", "SurfaceOfRevolution"]

_TWO_PI = 2.0 * math.pi
_EPS_RHO = 1e-12


@dataclass(frozen=True)
class ProfileLine:
    """Straight profile segment from ``start`` to ``end``, both (rho, z) [m]."""

    start: tuple[float, float]
    end: tuple[float, float]
    region: str = "surface"

    @property
    def length(self) -> float:
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def tangent(self) -> tuple[float, float]:
        L = self.length
        return ((self.end[0] - self.start[0]) / L, (self.end[1] - self.start[1]) / L)

    def point(self, v: Array) -> tuple[Array, Array]:
        tr, tz = self.tangent
        return self.start[0] + v * tr, self.start[1] + v * tz

    @property
    def end_tangent(self) -> tuple[float, float]:
        return self.tangent

    @property
    def start_tangent(self) -> tuple[float, float]:
        return self.tangent


@dataclass(frozen=True)
class ProfileArc:
    """Circular profile arc: ``centre`` (rho, z) [m], ``radius`` [m], from ``start_angle`` [rad] through
    the signed ``sweep`` [rad] (> 0 counter-clockwise in the (rho, z) plane)."""

    centre: tuple[float, float]
    radius: float
    start_angle: float
    sweep: float
    region: str = "surface"

    @property
    def length(self) -> float:
        return self.radius * abs(self.sweep)

    @property
    def sigma(self) -> float:
        return 1.0 if self.sweep > 0 else -1.0

    def _angle(self, v: Array) -> Array:
        return self.start_angle + self.sigma * v / self.radius

    def point(self, v: Array) -> tuple[Array, Array]:
        b = self._angle(v)
        return self.centre[0] + self.radius * np.cos(b), self.centre[1] + self.radius * np.sin(b)

    @property
    def start(self) -> tuple[float, float]:
        b = self.start_angle
        return (self.centre[0] + self.radius * math.cos(b), self.centre[1] + self.radius * math.sin(b))

    @property
    def end(self) -> tuple[float, float]:
        b = self.start_angle + self.sweep
        return (self.centre[0] + self.radius * math.cos(b), self.centre[1] + self.radius * math.sin(b))

    @property
    def start_tangent(self) -> tuple[float, float]:
        b = self.start_angle
        return (-self.sigma * math.sin(b), self.sigma * math.cos(b))

    @property
    def end_tangent(self) -> tuple[float, float]:
        b = self.start_angle + self.sweep
        return (-self.sigma * math.sin(b), self.sigma * math.cos(b))


Primitive = ProfileLine | ProfileArc


class SurfaceOfRevolution(Mandrel):
    """A surface of revolution about z from a continuous profile of :class:`ProfileLine`/:class:`ProfileArc`.

    Open profile ends off the axis are the domain boundary (margin measured along the end tangent);
    ends on the axis are poles; a profile that closes on itself (torus) has no boundary.
    """

    kind = "revolution"

    def __init__(self, profile: Sequence[Primitive]):
        prof = tuple(profile)
        if not prof:
            raise MandrelError("profile: needs at least one segment")
        for i, p in enumerate(prof):
            if not p.length > 0:
                raise MandrelError(f"profile[{i}]: zero length")
            if i and math.dist(prof[i - 1].end, p.start) > 1e-9:
                raise MandrelError(f"profile[{i}]: does not start where profile[{i - 1}] ends")
        self.profile = prof
        self._v0 = np.concatenate([[0.0], np.cumsum([p.length for p in prof])])
        self.profile_length = float(self._v0[-1])
        self.closed = math.dist(prof[0].start, prof[-1].end) < 1e-9
        self._open_start = (not self.closed) and prof[0].start[0] > _EPS_RHO
        self._open_end = (not self.closed) and prof[-1].end[0] > _EPS_RHO
        regs: list[str] = []
        for p in prof:
            if p.region not in regs:
                regs.append(p.region)
        self.regions = tuple(regs)
        self._labels = np.array([p.region for p in prof])
        # tuples for the scalar kernel
        self._ktab = []
        for i, p in enumerate(prof):
            if isinstance(p, ProfileLine):
                tr, tz = p.tangent
                self._ktab.append((0, p.start[0], p.start[1], tr, tz, p.length, float(self._v0[i])))
            else:
                self._ktab.append((1, p.centre[0], p.centre[1], p.radius, p.start_angle, p.sweep,
                                   float(self._v0[i])))

    # ---- profile closest point (vectorised) ------------------------------------------------------
    def _closest2d(self, rho: Array, z: Array) -> dict[str, Array]:
        n = rho.shape[0]
        best = np.full(n, np.inf)
        out = {k: np.zeros(n) for k in ("fr", "fz", "tr", "tz", "v", "km")}
        seg = np.zeros(n, dtype=int)
        for i, p in enumerate(self.profile):
            if isinstance(p, ProfileLine):
                tr, tz = p.tangent
                t = np.clip((rho - p.start[0]) * tr + (z - p.start[1]) * tz, 0.0, p.length)
                fr, fz = p.start[0] + t * tr, p.start[1] + t * tz
                ttr, ttz = np.full(n, tr), np.full(n, tz)
                vloc, km = t, np.zeros(n)
            else:
                a, sg, sw = p.radius, p.sigma, abs(p.sweep)
                ang = np.arctan2(z - p.centre[1], rho - p.centre[0])
                d = np.mod(sg * (ang - p.start_angle), _TWO_PI)
                if sw < _TWO_PI - 1e-12:
                    out_of = d > sw
                    to_end = (d - sw) < (_TWO_PI - d)
                    d = np.where(out_of, np.where(to_end, sw, 0.0), d)
                b = p.start_angle + sg * d
                cb, sb = np.cos(b), np.sin(b)
                fr, fz = p.centre[0] + a * cb, p.centre[1] + a * sb
                ttr, ttz = -sg * sb, sg * cb
                vloc, km = a * d, np.full(n, sg / a)
            d2 = (rho - fr) ** 2 + (z - fz) ** 2
            better = d2 < best
            best = np.where(better, d2, best)
            seg = np.where(better, i, seg)
            for k, val in (("fr", fr), ("fz", fz), ("tr", ttr), ("tz", ttz), ("v", vloc + self._v0[i]),
                           ("km", km)):
                out[k] = np.where(better, val, out[k])
        out["seg"] = seg
        return out

    def _polar(self, p: Array) -> tuple[Array, Array, Array, Array]:
        rho = np.hypot(p[:, 0], p[:, 1])
        safe = rho > 1e-300
        c = np.where(safe, p[:, 0] / np.where(safe, rho, 1.0), 1.0)
        s = np.where(safe, p[:, 1] / np.where(safe, rho, 1.0), 0.0)
        return rho, c, s, p[:, 2]

    def project(self, points: ArrayLike) -> SurfacePoint:
        p = as_points(points)
        rho, c, s, z = self._polar(p)
        q = self._closest2d(rho, z)
        nr, nz = q["tz"], -q["tr"]
        foot = np.stack([q["fr"] * c, q["fr"] * s, q["fz"]], axis=1)
        nrm = np.stack([nr * c, nr * s, nz], axis=1)
        along = (rho - q["fr"]) * nr + (z - q["fz"]) * nz
        dist = np.where(along < 0, -1.0, 1.0) * np.hypot(rho - q["fr"], z - q["fz"])
        return SurfacePoint(foot, nrm, dist)

    def profile_coordinates(self, points: ArrayLike) -> tuple[Array, Array, Array]:
        """(v [m] profile arclength, theta [rad] azimuth, rho [m] radius) of the projections."""
        p = as_points(points)
        rho, c, s, z = self._polar(p)
        q = self._closest2d(rho, z)
        return q["v"], np.arctan2(s, c), q["fr"]

    def curvature(self, points: ArrayLike) -> PrincipalCurvatures:
        p = as_points(points)
        rho, c, s, z = self._polar(p)
        q = self._closest2d(rho, z)
        km = q["km"]
        nr = q["tz"]
        fr = q["fr"]
        kp = np.where(fr > 1e-9, nr / np.where(fr > 1e-9, fr, 1.0), km)
        dm = np.stack([q["tr"] * c, q["tr"] * s, q["tz"]], axis=1)
        dp = np.stack([-s, c, np.zeros_like(c)], axis=1)
        swap = kp > km
        k1 = np.where(swap, kp, km)
        k2 = np.where(swap, km, kp)
        d1 = np.where(swap[:, None], dp, dm)
        d2 = np.where(swap[:, None], dm, dp)
        return PrincipalCurvatures(k1, k2, d1, d2)

    def region(self, points: ArrayLike) -> NDArray[np.str_]:
        p = as_points(points)
        rho, _, _, z = self._polar(p)
        return self._labels[self._closest2d(rho, z)["seg"]]

    def margin(self, points: ArrayLike) -> Array:
        p = as_points(points)
        rho, z = np.hypot(p[:, 0], p[:, 1]), p[:, 2]
        m = np.full(len(p), np.inf)
        if self._open_start:
            pr = self.profile[0]
            (r0, z0), (tr, tz) = pr.start, pr.start_tangent
            m = np.minimum(m, (rho - r0) * tr + (z - z0) * tz)
        if self._open_end:
            pr = self.profile[-1]
            (r1, z1), (tr, tz) = pr.end, pr.end_tangent
            m = np.minimum(m, (r1 - rho) * tr + (z1 - z) * tz)
        return m

    # ---- mesh ------------------------------------------------------------------------------------
    def _profile_polyline(self, resolution: float) -> tuple[Array, Array, NDArray[np.str_]]:
        rs, zs, labels = [], [], []
        for i, p in enumerate(self.profile):
            nseg = max(1, math.ceil(p.length / resolution))
            if isinstance(p, ProfileArc):
                nseg = max(nseg, math.ceil(abs(p.sweep) / (math.pi / 24)))
            v = np.linspace(0.0, p.length, nseg + 1)
            r, z = p.point(v)
            if i:
                r, z = r[1:], z[1:]
            rs.append(np.atleast_1d(r))
            zs.append(np.atleast_1d(z))
            labels += [p.region] * nseg
        r = np.concatenate(rs)
        z = np.concatenate(zs)
        if self.closed:
            r, z = r[:-1], z[:-1]
        return r, z, np.array(labels)

    def to_mesh(self, resolution: float = 0.004) -> trimesh.Trimesh:
        import trimesh

        r, z, seg_labels = self._profile_polyline(resolution)
        ntheta = max(24, math.ceil(_TWO_PI * float(np.max(r)) / resolution))
        th = np.linspace(0.0, _TWO_PI, ntheta, endpoint=False)
        verts: list[Array] = []
        ring: list[NDArray[np.int_]] = []
        count = 0
        for rj, zj in zip(r, z):
            if rj < _EPS_RHO:
                verts.append(np.array([[0.0, 0.0, zj]]))
                ring.append(np.full(ntheta, count))
                count += 1
            else:
                verts.append(np.stack([rj * np.cos(th), rj * np.sin(th), np.full(ntheta, zj)], axis=1))
                ring.append(count + np.arange(ntheta))
                count += ntheta
        faces: list[NDArray[np.int_]] = []
        flabels: list[str] = []
        nrings = len(r)
        pairs = [(j, j + 1) for j in range(nrings - 1)]
        if self.closed:
            pairs.append((nrings - 1, 0))
        k = np.arange(ntheta)
        k1 = (k + 1) % ntheta
        for idx, (j, jn) in enumerate(pairs):
            a, b = ring[j][k], ring[j][k1]
            d, c = ring[jn][k], ring[jn][k1]
            lab = seg_labels[idx]
            pole_j, pole_n = r[j] < _EPS_RHO, r[jn] < _EPS_RHO
            if not pole_j:
                faces.append(np.stack([a, b, d], axis=1))
                flabels += [lab] * ntheta
            if not pole_n:
                faces.append(np.stack([b, c, d], axis=1))
                flabels += [lab] * ntheta
        V = np.concatenate(verts)
        F = np.concatenate(faces)
        mesh = trimesh.Trimesh(V, F, process=False)
        mesh.metadata["face_regions"] = np.array(flabels)
        return mesh

    def _default_resolution(self) -> float:
        return max(min(self.profile_length / 60.0, 0.004), 5e-4)

    def to_dict(self) -> dict:  # pragma: no cover - subclasses override
        raise MandrelError("a bare SurfaceOfRevolution has no dictionary form; use a named subclass")

    def _make_kernel(self) -> _Kernel:
        return _RevolutionKernel(self)


class _RevolutionKernel(_Kernel):
    """Pure-Python closest point / margin of a surface of revolution (one point at a time)."""

    def __init__(self, m: SurfaceOfRevolution):
        super().__init__(m)
        self.tab = m._ktab
        self.single = len(self.tab) == 1 and self.tab[0][0] == 0
        pr0, pr1 = m.profile[0], m.profile[-1]
        self.m0 = (pr0.start, pr0.start_tangent) if m._open_start else None
        self.m1 = (pr1.end, pr1.end_tangent) if m._open_end else None

    def project(self, x: float, y: float, z: float) -> tuple[float, float, float, float, float, float]:
        return self.project_kn(x, y, z, 0.0, 0.0, 0.0)[:6]

    def project_kn(self, x: float, y: float, z: float, tx: float, ty: float, tz: float):
        rho = math.sqrt(x * x + y * y)
        if rho > 1e-300:
            c, s = x / rho, y / rho
        else:
            c, s = 1.0, 0.0
        best = math.inf
        bfr = bfz = btr = btz = bkm = 0.0
        for e in self.tab:
            if e[0] == 0:
                _, r0, z0, lr, lz, L, _v = e
                u = (rho - r0) * lr + (z - z0) * lz
                if u < 0.0:
                    u = 0.0
                elif u > L:
                    u = L
                fr, fz, ttr, ttz, km = r0 + u * lr, z0 + u * lz, lr, lz, 0.0
            else:
                _, cr, cz, a, b0, sw, _v = e
                sg = 1.0 if sw > 0 else -1.0
                aw = abs(sw)
                d = (sg * (math.atan2(z - cz, rho - cr) - b0)) % _TWO_PI
                if aw < _TWO_PI - 1e-12 and d > aw:
                    d = aw if (d - aw) < (_TWO_PI - d) else 0.0
                b = b0 + sg * d
                cb, sb = math.cos(b), math.sin(b)
                fr, fz, ttr, ttz, km = cr + a * cb, cz + a * sb, -sg * sb, sg * cb, sg / a
            d2 = (rho - fr) ** 2 + (z - fz) ** 2
            if d2 < best:
                best, bfr, bfz, btr, btz, bkm = d2, fr, fz, ttr, ttz, km
        nx, ny, nz = btz * c, btz * s, -btr
        kn = 0.0
        if tx or ty or tz:
            tn = tx * nx + ty * ny + tz * nz
            tx, ty, tz = tx - tn * nx, ty - tn * ny, tz - tn * nz
            tt = tx * tx + ty * ty + tz * tz
            cm = tx * btr * c + ty * btr * s + tz * btz  # along the meridian
            cp = -tx * s + ty * c  # along the parallel
            kp = btz / bfr if bfr > 1e-9 else bkm
            kn = (bkm * cm * cm + kp * cp * cp) / tt if tt > 0 else 0.0
        return (bfr * c, bfr * s, bfz, nx, ny, nz, kn)

    def margin(self, x: float, y: float, z: float) -> float:
        rho = math.sqrt(x * x + y * y)
        m = math.inf
        if self.m0 is not None:
            (r0, z0), (tr, tz) = self.m0
            m = min(m, (rho - r0) * tr + (z - z0) * tz)
        if self.m1 is not None:
            (r1, z1), (tr, tz) = self.m1
            m = min(m, (r1 - rho) * tr + (z1 - z) * tz)
        return m
