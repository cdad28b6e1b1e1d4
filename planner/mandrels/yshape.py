"""Y-shaped mandrel: three cylindrical branches A, B, C of one radius meeting at a blended junction.

Geometry (mandrel frame; the thesis gives no dimensions, these are chosen for a Fanuc M-20iA cell):
- junction centre ``O = (0, 0, length_a)``; branch A runs down the z axis from O to z = 0 (the chuck
  end, so that like every mandrel it starts at z = 0); branches B and C leave O in the x-z plane at
  ``arm_angle`` from +z (B towards +x, C towards -x). The default 60 deg is a symmetric Y: 120 deg between
  any two branches, and the part is mirror-symmetric in x (A->B and A->C plies are mirror images);
- each branch is a half-infinite tube of radius r about its axis ray from O, cut at ``length_*`` from O
  (the open ends are the domain boundary); the tubes are joined by a C2 cubic smooth-minimum of their
  distance functions, ``F = smin(d_A, smin(d_B, d_C))`` with blend width ``blend`` k (mirror-symmetric
  in x; the B-C crotch is blended first, so it differs slightly from the A-B and A-C crotches). This
  makes a fillet in the crotches and leaves every branch an exact cylinder beyond ``junction_length``
  (the region ``"junction"`` is the rest);
- defaults: r = 50 mm, A = 250 mm, B = C = 220 mm, k = 20 mm: about 0.43 m x 0.10 m x 0.40 m.

The implicit function ``F`` is a signed distance on the branches and close
to one in the junction; projection follows its gradient (Newton), curvatures come from its Hessian.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import MandrelError
from .base import (
    Array,
    FixedReference,
    Mandrel,
    PrincipalCurvatures,
    ReferenceField,
    SurfacePoint,
    _Kernel,
    as_points,
    positive,
    register,
)

if TYPE_CHECKING:  # pragma: no cover
    import trimesh

__all__ = ["RouteReference", "YShape"]

BRANCHES = ("A", "B", "C")


def _smin(a: Array, b: Array, k: float) -> tuple[Array, Array, Array]:
    """Cubic smooth minimum (C2): value, weight of ``a`` in the gradient, curvature factor h/k."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    f = np.minimum(a, b) - h**3 * k / 6.0
    wa = np.where(a < b, 1.0 - 0.5 * h**2, 0.5 * h**2)
    return f, wa, h / k


@register
class YShape(Mandrel):
    """Y-shape: ``radius`` r [m], branch lengths from the junction centre [m], ``arm_angle`` [rad],
    ``blend`` [m]. Regions ``"A"``, ``"B"``, ``"C"`` (exact cylinders) and ``"junction"``."""

    kind = "yshape"
    regions = ("A", "B", "C", "junction")

    def __init__(self, radius: float = 0.05, length_a: float = 0.25, length_b: float = 0.22,
                 length_c: float = 0.22, arm_angle: float = math.radians(60.0), blend: float = 0.02):
        self.radius = positive(radius, "radius")
        self.length_a = positive(length_a, "length_a")
        self.length_b = positive(length_b, "length_b")
        self.length_c = positive(length_c, "length_c")
        self.arm_angle = float(arm_angle)
        if not (math.radians(20) <= self.arm_angle <= math.radians(90)):
            raise MandrelError(
                f"arm_angle: must be within [20, 90] deg, got {math.degrees(self.arm_angle):.3g} deg"
            )
        self.blend = positive(blend, "blend")
        a = self.arm_angle
        self.centre = np.array([0.0, 0.0, self.length_a])
        self.axes = np.array(
            [[0.0, 0.0, -1.0], [math.sin(a), 0.0, math.cos(a)], [-math.sin(a), 0.0, math.cos(a)]]
        )
        self.lengths = np.array([self.length_a, self.length_b, self.length_c])
        ey = np.array([0.0, 1.0, 0.0])
        self.e2 = np.tile(ey, (3, 1))
        self.e1 = np.cross(ey, self.axes)
        self.junction_length = np.array([self._pure_start(i) for i in range(3)])
        for i in range(3):
            if self.junction_length[i] >= self.lengths[i] - 1e-3:
                raise MandrelError(
                    f"length_{BRANCHES[i].lower()}: branch {BRANCHES[i]} is shorter than its junction "
                    f"({self.junction_length[i]:.4f} m); make it longer or the blend smaller"
                )

    # ---- implicit function ------------------------------------------------------------------------
    def _dists(self, p: Array) -> tuple[Array, Array, Array, Array]:
        """Branch distances d (N, 3), gradients (N, 3, 3), axial coordinates t (N, 3), tube flags."""
        q = p - self.centre
        t = q @ self.axes.T  # (N, 3)
        w = q[:, None, :] - t[:, :, None] * self.axes[None, :, :]
        rho = np.linalg.norm(w, axis=2)
        qn = np.linalg.norm(q, axis=1)[:, None]
        tube = t > 0
        dist = np.where(tube, rho, np.broadcast_to(qn, rho.shape))
        vec = np.where(tube[:, :, None], w, np.broadcast_to(q[:, None, :], w.shape))
        safe = np.maximum(dist, 1e-300)
        g = vec / safe[:, :, None]
        return dist - self.radius, g, t, tube

    def implicit(self, points: ArrayLike, hessian: bool = False) -> tuple[Array, ...]:
        """``F (N,)`` [m], ``grad F (N, 3)`` (and ``Hessian (N, 3, 3)`` [1/m]) of the implicit surface."""
        p = as_points(points)
        d, g, t, tube = self._dists(p)
        k = self.blend
        # F = smin(d_A, smin(d_B, d_C)): mirror-symmetric in x (B <-> C)
        f1, wa1, c1 = _smin(d[:, 1], d[:, 2], k)
        g1 = wa1[:, None] * g[:, 1] + (1 - wa1)[:, None] * g[:, 2]
        f, wa2, c2 = _smin(d[:, 0], f1, k)
        grad = wa2[:, None] * g[:, 0] + (1 - wa2)[:, None] * g1
        if not hessian:
            return f, grad
        H = np.empty((len(p), 3, 3, 3))
        eye = np.eye(3)
        for i in range(3):
            u = self.axes[i]
            dist = d[:, i] + self.radius
            gi = g[:, i]
            P = np.where(tube[:, i, None, None], (eye - np.outer(u, u))[None], eye[None])
            H[:, i] = (P - gi[:, :, None] * gi[:, None, :]) / np.maximum(dist, 1e-300)[:, None, None]
        dg = g[:, 1] - g[:, 2]
        H1 = (
            wa1[:, None, None] * H[:, 1]
            + (1 - wa1)[:, None, None] * H[:, 2]
            - c1[:, None, None] * dg[:, :, None] * dg[:, None, :]
        )
        dg2 = g[:, 0] - g1
        Hf = (
            wa2[:, None, None] * H[:, 0]
            + (1 - wa2)[:, None, None] * H1
            - c2[:, None, None] * dg2[:, :, None] * dg2[:, None, :]
        )
        return f, grad, Hf

    def _pure_start(self, i: int) -> float:
        """Smallest axial distance from O beyond which branch i is an exact cylinder (blend inactive)."""
        phi = np.linspace(0.0, 2 * np.pi, 721)
        ring = np.cos(phi)[:, None] * self.e1[i] + np.sin(phi)[:, None] * self.e2[i]

        def ok(t: float) -> bool:  # the blend adds exactly 0 where it is inactive
            pts = self.centre + t * self.axes[i] + self.radius * ring
            d = self._dists(pts)[0]
            f, _ = self.implicit(pts)
            return bool(np.all(f == d[:, i]) and np.all(np.delete(d, i, axis=1) > 0))

        lo, hi = 0.0, float(self.lengths[i])
        if not ok(hi):
            return hi
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if ok(mid) else (mid, hi)
        return hi + 1e-3 * self.radius  # margin for the azimuth sampling

    # ---- Mandrel interface ------------------------------------------------------------------------
    def _newton(self, x: Array) -> tuple[Array, Array]:
        """Points on F = 0 reached from ``x`` along the gradient (Newton), and their unit normals."""
        x = x.copy()
        for _ in range(60):
            f, g = self.implicit(x)
            g2 = np.einsum("ij,ij->i", g, g)
            flat = g2 < 1e-12  # on the medial axis (e.g. the junction centre): nudge off it
            if np.any(flat):
                x[flat] += np.array([1e-7, 2e-7, 3e-7])
                continue
            if np.max(np.abs(f)) < 1e-14:
                break
            x = x - (f / g2)[:, None] * g
        f, g = self.implicit(x)
        return x, g / np.linalg.norm(g, axis=1, keepdims=True)

    def project(self, points: ArrayLike) -> SurfacePoint:
        """Closest points: Newton onto F = 0, then the fixed point x = Newton(q - ((q - x).n) n)."""
        p = as_points(points)
        f0, _ = self.implicit(p)
        x, n = self._newton(p)
        act = np.arange(len(p))
        for _ in range(30):
            v = p[act] - x[act]
            d = np.einsum("ij,ij->i", v, n[act])
            res = np.abs(v - d[:, None] * n[act]).sum(axis=1)
            keep = res > 2e-15  # q - x not yet along the normal
            act, v, d = act[keep], v[keep], d[keep]
            if not len(act):
                break
            xn, nn = self._newton(p[act] - d[:, None] * n[act])
            better = np.sum((p[act] - xn) ** 2, axis=1) <= np.sum(v * v, axis=1) * (1 + 1e-12)
            x[act[better]] = xn[better]
            n[act[better]] = nn[better]
            act = act[better]
        dist = np.sign(f0) * np.linalg.norm(p - x, axis=1)
        return SurfacePoint(x, n, dist)

    def curvature(self, points: ArrayLike) -> PrincipalCurvatures:
        x = self.project(points).points
        _, g, H = self.implicit(x, hessian=True)
        gn = np.linalg.norm(g, axis=1)
        n = g / gn[:, None]
        # tangent basis
        a = np.where(np.abs(n[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
        e1 = np.cross(n, a)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(n, e1)
        E = np.stack([e1, e2], axis=2)  # (N, 3, 2)
        S2 = np.einsum("nia,nij,njb->nab", E, H, E) / gn[:, None, None]
        w, v = np.linalg.eigh(S2)  # ascending
        d_lo = np.einsum("nia,na->ni", E, v[:, :, 0])
        d_hi = np.einsum("nia,na->ni", E, v[:, :, 1])
        return PrincipalCurvatures(w[:, 1], w[:, 0], d_hi, d_lo)

    def normal_curvature(self, points: ArrayLike, directions: ArrayLike) -> tuple[SurfacePoint, Array]:
        """As :meth:`Mandrel.normal_curvature`; the foot is the gradient (Newton) projection, which
        agrees with the closest point to O(d^2 kappa') -- used inside the geodesic integrators."""
        p = as_points(points)
        f0, _ = self.implicit(p)
        x, n = self._newton(p)
        sp = SurfacePoint(x, n, np.sign(f0) * np.linalg.norm(p - x, axis=1))
        _, g, H = self.implicit(sp.points, hessian=True)
        t = np.asarray(directions, dtype=float).reshape(-1, 3)
        t = t - np.einsum("ij,ij->i", t, sp.normals)[:, None] * sp.normals
        t = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)
        return sp, np.einsum("ni,nij,nj->n", t, H, t) / np.linalg.norm(g, axis=1)

    def _labels(self, x: Array) -> NDArray[np.int_]:
        """Branch index 0..2 of surface points on the pure cylinders, 3 in the junction."""
        d, _, t, _ = self._dists(x)
        i = np.argmin(d, axis=1)
        ti = t[np.arange(len(x)), i]
        return np.where(ti >= self.junction_length[i] - 1e-12, i, 3)

    def region(self, points: ArrayLike) -> NDArray[np.str_]:
        x = self.project(points).points
        return np.array(self.regions)[self._labels(x)]

    def margin(self, points: ArrayLike) -> Array:
        p = as_points(points)
        t = (p - self.centre) @ self.axes.T
        return np.min(self.lengths[None, :] - t, axis=1)

    def branch_index(self, branch: str) -> int:
        """0, 1, 2 for ``"A"``, ``"B"``, ``"C"``; :class:`MandrelError` listing them otherwise."""
        if branch not in BRANCHES:
            raise MandrelError(f"branch: must be one of {BRANCHES}, got {branch!r}")
        return BRANCHES.index(branch)

    def axis(self, branch: str) -> Array:
        """(3,) unit axis of ``branch``, pointing away from the junction."""
        return self.axes[self.branch_index(branch)].copy()

    def branch_point(self, branch: str, t: float, phi: float) -> Array:
        """(3,) point of ``branch`` at axial distance ``t`` [m] from O and azimuth ``phi`` [rad]
        (phi = 0 along ``y x axis``, phi = pi/2 along +y)."""
        i = self.branch_index(branch)
        return (
            self.centre
            + t * self.axes[i]
            + self.radius * (math.cos(phi) * self.e1[i] + math.sin(phi) * self.e2[i])
        )

    def default_reference(self, point: ArrayLike | None = None) -> ReferenceField:
        """The axis (pointing away from O) of the branch nearest ``point`` (branch A if no point)."""
        if point is None:
            return FixedReference(self.axes[0])
        x = self.project(point).points
        i = int(np.argmin(self._dists(x)[0][0]))
        return FixedReference(self.axes[i])

    def route_reference(self, start: str, end: str, blend: float | None = None) -> RouteReference:
        """Reference field for a course from branch ``start`` to branch ``end`` (see
        :class:`RouteReference`)."""
        return RouteReference(self, start, end, blend)

    def to_mesh(self, resolution: float = 0.004) -> trimesh.Trimesh:
        return _y_mesh(self, resolution)

    def _default_resolution(self) -> float:
        return 0.004

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "radius": self.radius,
            "length_a": self.length_a,
            "length_b": self.length_b,
            "length_c": self.length_c,
            "arm_angle": self.arm_angle,
            "blend": self.blend,
        }

    def _make_kernel(self) -> _Kernel:
        return _YKernel(self)


class RouteReference(ReferenceField):
    """Reference directions along a route ``start -> end`` of a Y-shape (thesis section 6.4.1 A).

    On the pure ``start`` branch: its axis pointing towards the junction; on the pure ``end`` branch:
    its axis pointing away; elsewhere (junction, third branch) a smoothstep blend of the two driven by
    the difference of the axial coordinates, over +-``blend`` (default r). The reference changes quickly
    across the junction, which is what gives constant-angle courses their high geodesic curvature there.
    """

    def __init__(self, y: YShape, start: str, end: str, blend: float | None = None):
        i, j = y.branch_index(start), y.branch_index(end)
        if i == j:
            raise MandrelError(f"route: start and end must differ, got {start!r} -> {end!r}")
        self.y, self.i, self.j = y, i, j
        self.start, self.end = start, end
        self.blend = positive(y.radius if blend is None else blend, "blend")
        self.a_start = -y.axes[i]
        self.a_end = y.axes[j].copy()
        self._k = _YKernel(y)

    def __call__(self, points: ArrayLike) -> Array:
        p = as_points(points)
        lab = self.y._labels(p)
        t = (p - self.y.centre) @ self.y.axes.T
        w = np.clip(0.5 + (t[:, self.j] - t[:, self.i]) / (2 * self.blend), 0.0, 1.0)
        w = w * w * (3 - 2 * w)
        w = np.where(lab == self.i, 0.0, np.where(lab == self.j, 1.0, w))
        return (1 - w)[:, None] * self.a_start + w[:, None] * self.a_end

    def at(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        lab, ti, tj = self._k.label_t(x, y, z, self.i, self.j)
        if lab == self.i:
            w = 0.0
        elif lab == self.j:
            w = 1.0
        else:
            w = min(1.0, max(0.0, 0.5 + (tj - ti) / (2 * self.blend)))
            w = w * w * (3 - 2 * w)
        a, b = self.a_start, self.a_end
        return ((1 - w) * a[0] + w * b[0], (1 - w) * a[1] + w * b[1], (1 - w) * a[2] + w * b[2])

    def __repr__(self) -> str:
        return f"RouteReference({self.start!r} -> {self.end!r}, blend={self.blend})"


class _YKernel(_Kernel):
    """Pure-Python implicit-function projection for :class:`YShape`."""

    def __init__(self, y: YShape):
        super().__init__(y)
        self.O = tuple(float(v) for v in y.centre)
        self.U: list[tuple[float, float, float]] = [(float(u[0]), float(u[1]), float(u[2])) for u in y.axes]
        self.r, self.k = y.radius, y.blend
        self.L = [float(v) for v in y.lengths]
        self.t0 = [float(v) for v in y.junction_length]

    def _branch(self, qx: float, qy: float, qz: float, u: tuple[float, float, float]):
        t = qx * u[0] + qy * u[1] + qz * u[2]
        if t > 0:
            wx, wy, wz = qx - t * u[0], qy - t * u[1], qz - t * u[2]
        else:
            wx, wy, wz = qx, qy, qz
        rho = math.sqrt(wx * wx + wy * wy + wz * wz)
        if rho < 1e-300:
            return -self.r, 1.0, 0.0, 0.0, t
        return rho - self.r, wx / rho, wy / rho, wz / rho, t

    def fgrad(self, x: float, y: float, z: float):
        qx, qy, qz = x - self.O[0], y - self.O[1], z - self.O[2]
        a = self._branch(qx, qy, qz, self.U[0])
        b = self._branch(qx, qy, qz, self.U[1])
        c = self._branch(qx, qy, qz, self.U[2])
        k = self.k
        db, dc = b[0], c[0]
        h = max(k - abs(db - dc), 0.0) / k
        f1 = min(db, dc) - h * h * h * k / 6.0
        w = (1.0 - 0.5 * h * h) if db < dc else 0.5 * h * h
        g1 = (w * b[1] + (1 - w) * c[1], w * b[2] + (1 - w) * c[2], w * b[3] + (1 - w) * c[3])
        da = a[0]
        h = max(k - abs(da - f1), 0.0) / k
        f = min(da, f1) - h * h * h * k / 6.0
        w = (1.0 - 0.5 * h * h) if da < f1 else 0.5 * h * h
        return f, w * a[1] + (1 - w) * g1[0], w * a[2] + (1 - w) * g1[1], w * a[3] + (1 - w) * g1[2]

    def _newton(self, x: float, y: float, z: float):
        for _ in range(60):
            f, gx, gy, gz = self.fgrad(x, y, z)
            g2 = gx * gx + gy * gy + gz * gz
            if g2 < 1e-12:
                x, y, z = x + 1e-7, y + 2e-7, z + 3e-7
                continue
            if abs(f) < 1e-14:
                break
            s = f / g2
            x, y, z = x - s * gx, y - s * gy, z - s * gz
        gn = math.sqrt(g2)
        return x, y, z, gx / gn, gy / gn, gz / gn

    def project(self, x: float, y: float, z: float) -> tuple[float, float, float, float, float, float]:
        px, py, pz, nx, ny, nz = self._newton(x, y, z)
        for _ in range(30):
            vx, vy, vz = x - px, y - py, z - pz
            d = vx * nx + vy * ny + vz * nz
            if abs(vx - d * nx) + abs(vy - d * ny) + abs(vz - d * nz) < 2e-15:
                break
            r = self._newton(x - d * nx, y - d * ny, z - d * nz)
            if (x - r[0]) ** 2 + (y - r[1]) ** 2 + (z - r[2]) ** 2 > (vx * vx + vy * vy + vz * vz) * (
                1 + 1e-12
            ):
                break
            px, py, pz, nx, ny, nz = r
        return (px, py, pz, nx, ny, nz)

    def project_kn(self, x: float, y: float, z: float, tx: float, ty: float, tz: float):
        """Projection and normal curvature along t (central difference of the normal, eps = 1e-5 m)."""
        px, py, pz, nx, ny, nz = self.project(x, y, z)
        tn = tx * nx + ty * ny + tz * nz
        tx, ty, tz = tx - tn * nx, ty - tn * ny, tz - tn * nz
        tt = math.sqrt(tx * tx + ty * ty + tz * tz)
        if tt < 1e-300:
            return (px, py, pz, nx, ny, nz, 0.0)
        e = 1e-5 / tt
        a = self.project(px + e * tx, py + e * ty, pz + e * tz)
        b = self.project(px - e * tx, py - e * ty, pz - e * tz)
        kn = ((a[3] - b[3]) * tx + (a[4] - b[4]) * ty + (a[5] - b[5]) * tz) / (2e-5 * tt)
        return (px, py, pz, nx, ny, nz, kn)

    def margin(self, x: float, y: float, z: float) -> float:
        qx, qy, qz = x - self.O[0], y - self.O[1], z - self.O[2]
        return min(L - (qx * u[0] + qy * u[1] + qz * u[2]) for L, u in zip(self.L, self.U))

    def label_t(self, x: float, y: float, z: float, i: int, j: int) -> tuple[int, float, float]:
        """(label 0..3, t_i, t_j) of a surface point."""
        qx, qy, qz = x - self.O[0], y - self.O[1], z - self.O[2]
        best, lab, ts = math.inf, 3, [0.0, 0.0, 0.0]
        for b in range(3):
            d, _, _, _, t = self._branch(qx, qy, qz, self.U[b])
            ts[b] = t
            if d < best:
                best, lab = d, b
        if ts[lab] < self.t0[lab] - 1e-12:
            lab = 3
        return lab, ts[i], ts[j]


def _fibonacci_sphere(n: int) -> Array:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _y_mesh(y: YShape, res: float):
    """Structured mesh: three tubes (exact cylinders) + a junction star-mapped from the unit sphere.

    The surface is star-shaped about O (each branch distance is linear along a ray from O and the smooth
    minimum is monotone), so every direction outside the three branch caps meets it exactly once.
    """
    import trimesh
    from scipy.spatial import ConvexHull

    r = y.radius
    nphi = max(24, math.ceil(2 * math.pi * r / res))
    phi = np.linspace(0.0, 2 * np.pi, nphi, endpoint=False)
    rings = []  # ring points at the junction boundary of each branch
    for i in range(3):
        rings.append(
            y.centre
            + y.junction_length[i] * y.axes[i]
            + r * (np.cos(phi)[:, None] * y.e1[i] + np.sin(phi)[:, None] * y.e2[i])
        )
    lam_c = max(float(np.linalg.norm(rg[0] - y.centre)) for rg in rings)
    spacing = res / (2.0 * lam_c)
    fib = _fibonacci_sphere(max(500, int(4 * np.pi / spacing**2)))
    keep = np.ones(len(fib), dtype=bool)
    for i in range(3):
        gamma = math.atan2(r, y.junction_length[i])
        keep &= fib @ y.axes[i] < math.cos(gamma + 0.6 * spacing)
    dirs_ring = [(rg - y.centre) / np.linalg.norm(rg - y.centre, axis=1, keepdims=True) for rg in rings]
    D = np.concatenate([fib[keep]] + dirs_ring + [y.axes])
    nf = int(keep.sum())
    ring_idx = [nf + i * nphi + np.arange(nphi) for i in range(3)]
    cap_idx = nf + 3 * nphi + np.arange(3)
    hull = ConvexHull(D)
    F = hull.simplices
    F = F[~np.isin(F, cap_idx).any(axis=1)]
    cen = D[F].mean(axis=1)
    nrm = np.cross(D[F[:, 1]] - D[F[:, 0]], D[F[:, 2]] - D[F[:, 0]])
    flip = np.einsum("ij,ij->i", nrm, cen) < 0
    F[flip] = F[flip][:, ::-1]
    # star map: F(O + lam w) = 0, monotone in lam
    lo = np.zeros(len(D))
    hi = np.full(len(D), 2.0 * lam_c + r)
    fh, _ = y.implicit(y.centre + hi[:, None] * D)
    if np.any(fh[:nf] <= 0):  # pragma: no cover - geometry guard
        raise MandrelError("YShape mesh: junction is not star-shaped within the search radius")
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        fm, _ = y.implicit(y.centre + mid[:, None] * D)
        inside = fm < 0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    V = y.centre + (0.5 * (lo + hi))[:, None] * D
    for i in range(3):
        V[ring_idx[i]] = rings[i]
    V = V[: nf + 3 * nphi]
    faces = [F]
    labels = [np.full(len(F), "junction")]
    verts = [V]
    count = len(V)
    k = np.arange(nphi)
    k1 = (k + 1) % nphi
    for i in range(3):
        t0, L = y.junction_length[i], y.lengths[i]
        nt = max(1, math.ceil((L - t0) / res))
        ts = np.linspace(t0, L, nt + 1)[1:]
        pts = (
            y.centre
            + ts[:, None, None] * y.axes[i]
            + r * (np.cos(phi)[None, :, None] * y.e1[i] + np.sin(phi)[None, :, None] * y.e2[i])
        )
        verts.append(pts.reshape(-1, 3))
        idx = [ring_idx[i]] + [count + j * nphi + k for j in range(nt)]
        count += nt * nphi
        for j in range(nt):
            a, b = idx[j][k], idx[j][k1]
            d, c = idx[j + 1][k], idx[j + 1][k1]
            faces.append(np.stack([a, b, d], 1))
            faces.append(np.stack([b, c, d], 1))
            labels.append(np.full(2 * nphi, BRANCHES[i]))
    mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
    mesh.metadata["face_regions"] = np.concatenate(labels)
    return mesh
