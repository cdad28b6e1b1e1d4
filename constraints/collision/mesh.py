"""Signed distance to a closed triangle mesh: the mesh held as small coal BVHs with best-first queries, point
signs by angle-weighted pseudo-normals (:class:`_MeshSolid`); closest points on triangles; surface samples of
primitives and meshes (the penetration depth of a convex body is that of its deepest sample).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import coal
import numpy as np
from numpy.typing import NDArray

from kinematics.errors import InvalidInputError

from ..margin import Array

IndexArray = NDArray[np.integer[Any]]
"""Integer indices (faces ``(F, 3)``, triangle ids)."""

if TYPE_CHECKING:  # pragma: no cover
    from .bodies import CollisionBody

__all__ = ["surface_samples"]


def _tf(T: Array) -> coal.Transform3s:
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def surface_samples(kind: str, dims: Sequence[float] | Array, spacing: float) -> Array:
    """Points ``(S, 3)`` [m] on the surface of a primitive in its own frame (z = axis), spacing about
    ``spacing`` [m]: ``kind`` "box" (dims = sizes x, y, z), "capsule" (radius, length), "cylinder" (radius,
    length); vertices / rims included."""
    import trimesh

    if kind == "box":
        m = trimesh.creation.box(extents=dims)
    elif kind == "capsule":
        m = trimesh.creation.capsule(height=dims[1], radius=dims[0], count=[24, 24])
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(radius=dims[0], height=dims[1], sections=48)
    else:
        raise InvalidInputError(f"surface_samples: kind must be box, capsule or cylinder, got {kind!r}")
    return _mesh_samples(np.asarray(m.vertices), np.asarray(m.faces), spacing)


def _mesh_samples(V: Array, F: Array, spacing: float) -> Array:
    """Vertices, edge points and face points of a triangle mesh at about ``spacing``."""
    pts = [V]
    E = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    for a, b in E:
        n = int(np.linalg.norm(V[b] - V[a]) // spacing)
        if n > 0:
            t = np.arange(1, n + 1)[:, None] / (n + 1)
            pts.append(V[a] + t * (V[b] - V[a]))
    for f in F:
        A, B, C = V[f]
        e1, e2 = B - A, C - A
        area = 0.5 * np.linalg.norm(np.cross(e1, e2))
        n = int(area / spacing**2)
        if n > 0:
            k = math.ceil(math.sqrt(2 * n))
            u, v = np.meshgrid(np.arange(1, k) / k, np.arange(1, k) / k)
            keep = (u + v) < 1.0 - 0.5 / k
            pts.append(A + u[keep][:, None] * e1 + v[keep][:, None] * e2)
    return np.unique(np.concatenate(pts, axis=0).round(12), axis=0)


def _closest_on_triangles(p: Array, A: Array, B: Array, C: Array) -> Array:
    """Closest points ``(k, 3)`` to ``p (3,)`` on triangles ``A, B, C (k, 3)`` (Ericson's region tests)."""
    return _closest_on_triangles_many(np.broadcast_to(p, A.shape), A, B, C)


def _closest_on_triangles_many(p: Array, A: Array, B: Array, C: Array) -> Array:
    """Closest points ``(k, 3)`` of points ``p (k, 3)`` on triangles ``A, B, C (k, 3)`` (Ericson's region
    tests)."""
    ab, ac, ap = B - A, C - A, p - A
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - B
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - C
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = 1.0 / (va + vb + vc)
        v, w = vb * den, vc * den
        out = A + v[:, None] * ab + w[:, None] * ac  # face region
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    out[m] = A[m] + t_ab[m, None] * ab[m]
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    out[m] = A[m] + t_ac[m, None] * ac[m]
    m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    out[m] = B[m] + t_bc[m, None] * (C[m] - B[m])
    m = (d1 <= 0) & (d2 <= 0)
    out[m] = A[m]
    m = (d3 >= 0) & (d4 <= d3)
    out[m] = B[m]
    m = (d6 >= 0) & (d5 <= d6)
    out[m] = C[m]
    return out


class _MeshSolid:
    """A closed, outward-oriented triangle mesh held as small coal BVHs ("chunks"), and point signs by
    angle-weighted pseudo-normals.

    coal's single-BVH distance to a shape starts from triangle 0 and bounds a large query shape loosely (its
    swept-sphere BV), so it visits most of a dense mesh near a head-sized body. Here the convex queries run
    best-first over the chunks with exact point-to-body lower bounds (:meth:`query_convex`, and
    :meth:`query_point` for points). Exact either way; the cost still grows with the mesh area under a
    body lying parallel to the surface (every triangle there is nearly as close).
    """

    def __init__(self, V: Array, F: IndexArray, chunk: int = 128):
        self.V, self.F = V, F
        e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
        n = np.cross(e1, e2)
        self.face_n = n / np.linalg.norm(n, axis=1, keepdims=True)
        vn = np.zeros_like(V)
        for k in range(3):
            a = V[F[:, (k + 1) % 3]] - V[F[:, k]]
            b = V[F[:, (k + 2) % 3]] - V[F[:, k]]
            cosang = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
            np.add.at(vn, F[:, k], np.arccos(np.clip(cosang, -1, 1))[:, None] * self.face_n)
        self.vertex_n = vn / np.linalg.norm(vn, axis=1, keepdims=True)
        self.edge_n: dict[tuple[int, int], Array] = {}
        for fi, f in enumerate(F.tolist()):
            for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
                key = (min(a, b), max(a, b))
                self.edge_n[key] = self.edge_n.get(key, 0.0) + self.face_n[fi]
        cen = V[F].mean(axis=1)
        self._geoms, self._ids, cc, rr = [], [], [], []
        for ids in _split(cen, np.arange(len(F)), chunk):
            vi = np.unique(F[ids])
            remap = np.full(len(V), -1, dtype=np.int64)
            remap[vi] = np.arange(len(vi))
            g = _bvh(V[vi], remap[F[ids]])
            self._geoms.append(g)
            self._ids.append(ids)
            P = V[vi]
            c = 0.5 * (P.min(axis=0) + P.max(axis=0))
            cc.append(c)
            rr.append(float(np.max(np.linalg.norm(P - c, axis=1))))
        self._cen, self._rad = np.array(cc), np.array(rr)
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        self._req.gjk_tolerance = 1e-9
        self._I = coal.Transform3s()
        self._sphere = coal.Sphere(0.0)

    def query_convex(self, body: CollisionBody, T: Array) -> tuple[float, Array, Array, int]:
        """Distance from the mesh (its own frame) to the convex ``body`` placed at ``T (4, 4)`` in that frame:
        ``(d, p_mesh, p_body, triangle)``; ``d <= 0`` once it crosses the surface (then only its sign counts).

        Best-first over the chunks with the lower bound ``dist(c_k, body) - r_k`` (chunk bounding spheres
        ``(c_k, r_k)``; :meth:`CollisionBody.point_distance_lower_bound`), exact coal distances per chunk
        until the bound passes the best distance found.
        """
        R, t = T[:3, :3], T[:3, 3]
        lb = body.point_distance_lower_bound((self._cen - t) @ R) - self._rad
        order = np.argsort(lb)
        tf = _tf(T)
        best, pm, pc, tri = math.inf, None, None, -1
        req, ident, geometry = self._req, self._I, body.geometry
        for i in order.tolist():
            if lb[i] >= best or best <= 0.0:
                break
            res = coal.DistanceResult()
            d = coal.distance(self._geoms[i], ident, geometry, tf, req, res)
            if d < best:
                best, pm, pc, tri = (
                    d,
                    res.getNearestPoint1(),
                    res.getNearestPoint2(),
                    int(self._ids[i][res.b1]),
                )
        return float(best), np.array(pm), np.array(pc), tri

    def pseudo_normal(self, tri: int, p: Array) -> Array:
        """Outward pseudo-normal of the feature of triangle ``tri`` nearest to its point ``p``."""
        f = self.F[tri]
        A, B, C = self.V[f]
        v0, v1, v2 = B - A, C - A, p - A
        d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
        d20, d21 = v2 @ v0, v2 @ v1
        den = d00 * d11 - d01 * d01
        lb = (d11 * d20 - d01 * d21) / den
        lc = (d00 * d21 - d01 * d20) / den
        lam = np.array([1.0 - lb - lc, lb, lc])
        small = lam < 1e-9
        if small.sum() == 0:
            return self.face_n[tri]
        if small.sum() == 1:
            k = int(np.flatnonzero(small)[0])
            a, b = int(f[(k + 1) % 3]), int(f[(k + 2) % 3])
            n = self.edge_n[(min(a, b), max(a, b))]
            return n / np.linalg.norm(n)
        return self.vertex_n[f[int(np.argmax(lam))]]

    def query_point(self, p: Array) -> tuple[float, Array, int]:
        """Unsigned distance from the surface to the point ``p (3,)`` (mesh frame): ``(d, surface point,
        triangle)``; best-first over the chunks with the bound ``|p - c_k| - r_k``."""
        lb = np.linalg.norm(self._cen - p, axis=1) - self._rad
        order = np.argsort(lb)
        tf = coal.Transform3s(np.eye(3), np.ascontiguousarray(p, dtype=float))
        best, q, tri = math.inf, p, -1
        for i in order.tolist():
            if lb[i] >= best:
                break
            res = coal.DistanceResult()
            d = coal.distance(self._geoms[i], self._I, self._sphere, tf, self._req, res)
            if d < best:
                best, q, tri = d, np.array(res.getNearestPoint1()), int(self._ids[i][res.b1])
        return float(best), q, tri

    def depths(self, P: Array) -> tuple[Array, Array]:
        """``(depth (S,), surface (S, 3))``: depth below the surface [m] (< 0 outside) of points ``P (S, 3)``
        (exact point distances, signs by pseudo-normals)."""
        depth = np.empty(len(P))
        surf = np.empty_like(P)
        for i, p in enumerate(P):
            d, q, tri = self.query_point(p)
            surf[i] = q
            depth[i] = -d if self.pseudo_normal(tri, q) @ (p - q) >= 0.0 else d
        return depth, surf


def _bvh(V: Array, F: IndexArray) -> coal.BVHModelOBBRSS:
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(F), len(V))
    bvh.addVertices(np.ascontiguousarray(V, dtype=float))
    bvh.addTriangles(np.ascontiguousarray(F, dtype=np.int64))
    bvh.endModel()
    return bvh


def _split(cen: Array, ids: IndexArray, leaf: int) -> list[IndexArray]:
    """Median splits of triangle ids along the longest extent of their centroids, down to ``leaf``."""
    if len(ids) <= leaf:
        return [ids]
    P = cen[ids]
    ax = int(np.argmax(P.max(axis=0) - P.min(axis=0)))
    order = ids[np.argsort(P[:, ax], kind="stable")]
    h = len(order) // 2
    return _split(cen, order[:h], leaf) + _split(cen, order[h:], leaf)
