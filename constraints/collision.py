"""Collision bodies of the cell and signed distances between them (coal), with witness points and gradients
over the 13 cell joints.

**Bodies.** Simple convex shapes (``coal.Box``, ``coal.Capsule``, ``coal.Cylinder``, ``coal.Convex`` hulls)
for the AFP head, flange, forearm, platform top, spindle and chuck, and the mandrel as a triangle mesh
(``coal.BVHModelOBBRSS``). Each body is fixed to one cell frame: ``"world"``, ``"link1"`` .. ``"link6"``
(DH frames of :meth:`SerialRobot.frames`), ``"flange"``, ``"roller"`` (F_t^S), ``"top"`` (F_t^P),
``"spindle"`` (F_t^P · Rz(φ)) or ``"mandrel"`` (:meth:`Cell.T_world_mandrel`); every distance is in the
world frame. The default dimensions (:meth:`CollisionModel.default`) are assumptions (the thesis gives none).

**Signed distance.** ``d = n · (p_b - p_a)`` with witness points ``p_a`` on A and ``p_b`` on B and the unit
normal ``n`` from A to B; ``d > 0`` separated, ``d < 0`` penetrating (``-d`` the penetration depth).

- convex-convex: coal's GJK/EPA with ``enable_signed_distance`` (exact up to its tolerances).
- convex-mesh: coal treats a mesh as a triangle *surface*: it returns the distance to the surface, also
  when the convex body is entirely inside, and only a small triangle-level value when the body crosses the
  surface. Here the mesh is taken as the boundary of a closed solid (outward-oriented, watertight): a
  positive coal distance is kept if the convex witness point lies outside (sign by the angle-weighted
  pseudo-normal of the nearest feature); otherwise the penetration depth is the depth of the deepest of
  the convex body's *sample points* (its vertices, plus surface samples at ``sample_spacing``) below the mesh
  surface. That is exact for a polytope against a locally planar surface and a lower bound in general
  (within the sample spacing's sagitta). Mesh-mesh pairs are not supported.

**Gradient.** The witness points move with their bodies to first order, so
``dd/dx = n^T (J_b(p_b) - J_a(p_a))`` with the point Jacobians ``J (3, 13)`` of the two frames (the serial
chain up to the body's link; the platform pose through ``[I, -[p - c]_x E]``; the spindle angle about the
top's z axis). Valid where the witness pair is unique (not across a switch of the nearest features).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import casadi as ca
import coal
import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics.cell import N_JOINTS
from kinematics.errors import InvalidInputError
from kinematics.transforms import T_from_pose, as_array, check_transform, euler_zyx_rate_matrix, rot_z, skew

from .margin import Array, Margin

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = [
    "FRAMES",
    "Clearance",
    "ClearanceReport",
    "CollisionBody",
    "CollisionModel",
    "PairDistance",
    "surface_samples",
]

FRAMES = ("world", "link1", "link2", "link3", "link4", "link5", "link6", "flange", "roller", "top", "spindle",
          "mandrel")

_LINK = {"link1": 0, "link2": 1, "link3": 2, "link4": 3, "link5": 4, "link6": 5, "flange": 6, "roller": 6}


def _T_or_eye(T: ArrayLike | None) -> Array:
    return np.eye(4) if T is None else np.asarray(T, float)


def _tf(T: Array) -> coal.Transform3s:
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def surface_samples(kind: str, dims: Sequence[float], spacing: float) -> Array:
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
    """Closest points ``(k, 3)`` of points ``p (k, 3)`` on triangles ``A, B, C (k, 3)`` (Ericson's region tests)."""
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
        out = A + v[:, None] * ab + w[:, None] * ac                              # face region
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

    def __init__(self, V: Array, F: Array, chunk: int = 128):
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
                best, pm, pc, tri = d, res.getNearestPoint1(), res.getNearestPoint2(), int(self._ids[i][res.b1])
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
        """Unsigned distance from the surface to the point ``p (3,)`` (mesh frame): ``(d, surface point, triangle)``;
        best-first over the chunks with the bound ``|p - c_k| - r_k``."""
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


def _bvh(V: Array, F: Array) -> coal.BVHModelOBBRSS:
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(F), len(V))
    bvh.addVertices(np.ascontiguousarray(V, dtype=float))
    bvh.addTriangles(np.ascontiguousarray(F, dtype=np.int64))
    bvh.endModel()
    return bvh


def _split(cen: Array, ids: Array, leaf: int) -> list[Array]:
    """Median splits of triangle ids along the longest extent of their centroids, down to ``leaf``."""
    if len(ids) <= leaf:
        return [ids]
    P = cen[ids]
    ax = int(np.argmax(P.max(axis=0) - P.min(axis=0)))
    order = ids[np.argsort(P[:, ax], kind="stable")]
    h = len(order) // 2
    return _split(cen, order[:h], leaf) + _split(cen, order[h:], leaf)


@dataclass(frozen=True, eq=False)
class CollisionBody:
    """One collision body fixed to a cell frame.

    Attributes:
        name: unique name.
        frame: one of :data:`FRAMES`.
        T_frame_body: ``(4, 4)`` pose of the body (its shape frame) in ``frame`` [m].
        geometry: the coal geometry.
        kind: ``"convex"`` or ``"mesh"``.
        samples: ``(S, 3)`` [m] surface points in the body frame (penetration depth against meshes).
        shape: ``"box"``, ``"capsule"``, ``"cylinder"``, ``"convex"`` or ``"mesh"``; ``dims`` its sizes.
        planes: ``(P, 4)`` outward face planes ``[n, o]`` (``n · a <= o`` inside) of a polytope body.
    """

    name: str
    frame: str
    T_frame_body: Array
    geometry: Any
    kind: str
    samples: Array
    shape: str = "convex"
    dims: tuple[float, ...] = ()
    _solid: _MeshSolid | None = field(default=None, repr=False)
    planes: Array = field(default_factory=lambda: np.zeros((0, 4)), repr=False)

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise InvalidInputError(f"CollisionBody {self.name!r}: unknown frame {self.frame!r}; frames are "
                                    f"{', '.join(FRAMES)}")
        object.__setattr__(self, "T_frame_body", check_transform(self.T_frame_body, f"{self.name}.T_frame_body"))

    def point_distance_lower_bound(self, P: Array) -> Array:
        """``(K,)`` lower bounds [m] of the distances from points ``P (K, 3)`` (body frame) to the body: exact for
        box, capsule and cylinder; the largest face-plane distance for a hull (exact in front of a face)."""
        if self.shape == "box":
            return np.linalg.norm(np.maximum(np.abs(P) - 0.5 * np.asarray(self.dims), 0.0), axis=1)
        if self.shape == "capsule":
            r, L = self.dims
            z = np.clip(P[:, 2], -0.5 * L, 0.5 * L)
            return np.maximum(np.sqrt(P[:, 0] ** 2 + P[:, 1] ** 2 + (P[:, 2] - z) ** 2) - r, 0.0)
        if self.shape == "cylinder":
            r, L = self.dims
            return np.hypot(np.maximum(np.hypot(P[:, 0], P[:, 1]) - r, 0.0), np.maximum(np.abs(P[:, 2]) - 0.5 * L, 0.0))
        if len(self.planes):
            return np.maximum((P @ self.planes[:, :3].T - self.planes[:, 3]).max(axis=1), 0.0)
        return np.zeros(len(P))

    @classmethod
    def box(cls, name: str, frame: str, size: ArrayLike, T_frame_body: ArrayLike | None = None,
            sample_spacing: float = 2e-2) -> CollisionBody:
        """A box of edge lengths ``size (3,)`` [m] centred at ``T_frame_body``."""
        s = as_array(size, "size", (3,))
        if s.shape != (3,) or np.any(s <= 0):
            raise InvalidInputError(f"CollisionBody.box {name!r}: size must be 3 lengths > 0, got {s.tolist()}")
        return cls(name, frame, _T_or_eye(T_frame_body), coal.Box(*s), "convex",
                   surface_samples("box", s, sample_spacing), "box", tuple(float(v) for v in s))

    @classmethod
    def capsule(cls, name: str, frame: str, radius: float, length: float, T_frame_body: ArrayLike | None = None,
                sample_spacing: float = 2e-2) -> CollisionBody:
        """A capsule along z of the body frame: segment ``length`` [m] centred at the origin, ``radius`` [m]."""
        if not (radius > 0 and length > 0):
            raise InvalidInputError(f"CollisionBody.capsule {name!r}: radius and length must be > 0")
        return cls(name, frame, _T_or_eye(T_frame_body), coal.Capsule(radius, length), "convex",
                   surface_samples("capsule", (radius, length), sample_spacing), "capsule", (radius, length))

    @classmethod
    def cylinder(cls, name: str, frame: str, radius: float, length: float, T_frame_body: ArrayLike | None = None,
                 sample_spacing: float = 2e-2) -> CollisionBody:
        """A cylinder along z of the body frame, centred at the origin [m]."""
        if not (radius > 0 and length > 0):
            raise InvalidInputError(f"CollisionBody.cylinder {name!r}: radius and length must be > 0")
        return cls(name, frame, _T_or_eye(T_frame_body), coal.Cylinder(radius, length), "convex",
                   surface_samples("cylinder", (radius, length), sample_spacing), "cylinder", (radius, length))

    @classmethod
    def convex(cls, name: str, frame: str, points: ArrayLike, T_frame_body: ArrayLike | None = None,
               sample_spacing: float = 2e-2) -> CollisionBody:
        """The convex hull of ``points (N, 3)`` [m] (given in the body frame)."""
        from scipy.spatial import ConvexHull, QhullError

        P = as_array(points, "points", (3,)).reshape(-1, 3)
        try:
            hull = ConvexHull(P)
        except QhullError as exc:   # flat or degenerate point sets
            raise InvalidInputError(f"CollisionBody.convex {name!r}: points have no 3-D hull ({exc})") from None
        V = P[hull.vertices]
        remap = {int(v): i for i, v in enumerate(hull.vertices)}
        F = np.array([[remap[int(a)] for a in s] for s in hull.simplices])
        # outward orientation
        c = V.mean(axis=0)
        n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        flip = np.einsum("ij,ij->i", n, V[F[:, 0]] - c) < 0
        F[flip] = F[flip][:, ::-1]
        pts = coal.StdVec_Vec3s()
        for v in V:
            pts.append(np.ascontiguousarray(v))
        tris = coal.StdVec_Triangle()
        for a, b, d in F:
            tris.append(coal.Triangle(int(a), int(b), int(d)))
        n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        planes = np.c_[n, np.einsum("ij,ij->i", n, V[F[:, 0]])]
        return cls(name, frame, _T_or_eye(T_frame_body), coal.Convex(pts, tris), "convex",
                   _mesh_samples(V, F, sample_spacing), "convex", (), None, planes)

    @classmethod
    def mesh(cls, name: str, frame: str, vertices: ArrayLike, faces: ArrayLike,
             T_frame_body: ArrayLike | None = None, chunk: int = 128) -> CollisionBody:
        """A closed triangle mesh ``vertices (V, 3)`` [m], ``faces (F, 3)`` (outward orientation is fixed by the
        sign of the enclosed volume), held as ``chunk``-triangle coal BVHs (see :class:`_MeshSolid`)."""
        V = as_array(vertices, "vertices", (3,)).reshape(-1, 3)
        F = np.asarray(faces, dtype=np.int64)
        if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0 or F.min() < 0 or F.max() >= len(V):
            raise InvalidInputError(f"CollisionBody.mesh {name!r}: faces must be (F, 3) vertex indices < {len(V)}")
        vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0
        if vol < 0:
            F = F[:, ::-1].copy()
        solid = _MeshSolid(V, F, chunk)
        return cls(name, frame, _T_or_eye(T_frame_body), solid, "mesh", V.copy(), "mesh", (), solid)


class PairDistance(NamedTuple):
    """Signed distance of one body pair (A, B), world frame.

    Attributes:
        pair: ``(name_a, name_b)``.
        distance: [m] ``normal · (point_b - point_a)``; < 0 = penetration.
        point_a, point_b: ``(3,)`` [m] witness points on A and B.
        normal: ``(3,)`` unit normal from A to B.
        gradient: ``(13,)`` d distance / d x (``None`` if not requested).
    """

    pair: tuple[str, str]
    distance: float
    point_a: Array
    point_b: Array
    normal: Array
    gradient: Array | None


class Clearance(NamedTuple):
    """Signed distances of all checked pairs at one configuration (rows in :attr:`CollisionModel.pairs`).

    Attributes:
        pairs: ``P`` pairs ``(name_a, name_b)``.
        distance: ``(P,)`` [m].
        point_a, point_b, normal: ``(P, 3)`` [m] witness points and unit normals (A to B), world frame.
        gradient: ``(P, 13)``.
    """

    pairs: tuple[tuple[str, str], ...]
    distance: Array
    point_a: Array
    point_b: Array
    normal: Array
    gradient: Array


class ClearanceReport(NamedTuple):
    """Clearances along a plan.

    Attributes:
        pairs: the ``P`` checked pairs.
        distance: ``(M, P)`` [m] signed distances at each of the M waypoints.
        min_distance: ``(M,)`` [m] the smallest per waypoint.
        worst_pair: ``(M,)`` int index into ``pairs`` of the smallest.
        colliding: ``(M,)`` bool, ``min_distance < minimum``.
        first_collision: index of the first colliding waypoint, or ``None``.
    """

    pairs: tuple[tuple[str, str], ...]
    distance: Array
    min_distance: Array
    worst_pair: NDArray[np.int64]
    colliding: NDArray[np.bool_]
    first_collision: int | None


class CollisionModel:
    """Collision bodies placed with the cell's frames, and the pairs to check."""

    def __init__(self, cell: Cell, bodies: Sequence[CollisionBody], pairs: Sequence[tuple[str, str]]):
        self.cell = cell
        self.bodies = {b.name: b for b in bodies}
        if len(self.bodies) != len(bodies):
            raise InvalidInputError("CollisionModel: body names must be unique")
        known = ", ".join(self.bodies)
        checked = []
        for pr in pairs:
            if len(pr) != 2:
                raise InvalidInputError(f"CollisionModel: a pair is two body names, got {pr!r}")
            for n in pr:
                if n not in self.bodies:
                    raise InvalidInputError(f"CollisionModel: unknown body {n!r} in pair {tuple(pr)}; bodies are {known}")
            a, b = (self.bodies[n] for n in pr)
            if a.kind == "mesh" and b.kind == "mesh":
                raise InvalidInputError(f"CollisionModel: pair {tuple(pr)}: mesh-mesh distances are not supported")
            if pr[0] == pr[1]:
                raise InvalidInputError(f"CollisionModel: pair {tuple(pr)} names one body twice")
            checked.append((str(pr[0]), str(pr[1])))
        self.pairs: tuple[tuple[str, str], ...] = tuple(checked)
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        self._req.gjk_tolerance = 1e-9       # tight: the gradients are taken at the witness points
        self._req.epa_tolerance = 1e-9
        self._frames_used = {b.frame for b in self.bodies.values()}

    # ------------------------------------------------------------------ construction
    @classmethod
    def default(cls, cell: Cell, mandrel: Any = None, pairs: Sequence[tuple[str, str]] | None = None,
                head_clearance: float = 0.03, sample_spacing: float = 2e-2) -> CollisionModel:
        """The default bodies (dimensions are assumptions) and pairs.

        Robot side: ``head`` (a 120 x 100 x 170 mm box in the roller frame whose front face is
        ``head_clearance`` behind the press point; the roller itself is not a body, it touches the mandrel
        by design), ``bracket`` (convex hull of the flange plate ±60 mm and the head's back face),
        ``flange`` (wrist housing: cylinder r = 70 mm, 100 mm long, behind the flange face), ``forearm`` (capsule along axis 4 over the middle of the forearm,
        r = 0.1·d4 + 5 mm). Platform side: ``top`` (plate: cylinder through the spherical joints + 20 mm,
        20 mm thick, below F_t^P), ``spindle`` (rotary stage: cylinder r = 100 mm from the top to 40 mm
        below the mandrel frame), ``chuck`` (cylinder r = 80 mm, the last 40 mm below the mandrel frame,
        turning with φ) and ``mandrel`` (the mesh: a ``trimesh.Trimesh`` or ``(vertices, faces)`` in the
        mandrel frame; optional). Default pairs: every robot-side body against every platform-side body.
        """
        robot, plat = cell.robot, cell.platform
        p = robot.params
        # head: a block behind the press point in the roller frame (z into the mandrel); bracket: hull of the
        # flange plate and the block's back face
        hx, hy, hz = 0.12, 0.10, 0.17
        T_fr = cell.T_flange_roller
        T_head = T_fr @ T_from_pose([0, 0, -head_clearance - 0.5 * hz, 0, 0, 0])
        back = np.array([[sx * hx / 2, sy * hy / 2, -head_clearance - hz, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
        back_f = (T_fr @ back.T).T[:, :3]
        plate = np.array([[sx * 0.06, sy * 0.06, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
        bodies = [CollisionBody.box("head", "flange", (hx, hy, hz), T_head, sample_spacing),
                  CollisionBody.convex("bracket", "flange", np.vstack([plate, back_f]), sample_spacing=sample_spacing),
                  CollisionBody.cylinder("flange", "flange", 0.07, 0.10, T_from_pose([0, 0, -0.05, 0, 0, 0]),
                                         sample_spacing)]
        d4 = float(p.d[3])
        z0, z1 = -0.85 * d4, -0.25 * d4
        bodies.append(CollisionBody.capsule("forearm", "link4", 0.1 * d4 + 0.005, z1 - z0,
                                            T_from_pose([0, 0, 0.5 * (z0 + z1), 0, 0, 0]), sample_spacing))
        r_top = float(np.max(np.linalg.norm(plat.params.T[:, :2], axis=1))) + 0.02
        h = float(cell.T_top_mandrel[2, 3])
        bodies += [
            CollisionBody.cylinder("top", "top", r_top, 0.02, T_from_pose([0, 0, -0.01, 0, 0, 0]), sample_spacing),
            CollisionBody.cylinder("spindle", "top", 0.10, h - 0.04, T_from_pose([0, 0, 0.5 * (h - 0.04), 0, 0, 0]),
                                   sample_spacing),
            CollisionBody.cylinder("chuck", "spindle", 0.08, 0.04, T_from_pose([0, 0, h - 0.02, 0, 0, 0]),
                                   sample_spacing),
        ]
        robot_side, plat_side = ["head", "bracket", "flange", "forearm"], ["top", "spindle", "chuck"]
        if mandrel is not None:
            V, F = (mandrel.vertices, mandrel.faces) if hasattr(mandrel, "faces") else mandrel
            bodies.append(CollisionBody.mesh("mandrel", "mandrel", np.asarray(V, float), np.asarray(F)))
            plat_side.append("mandrel")
        if pairs is None:
            pairs = [(a, b) for a in robot_side for b in plat_side]
        return cls(cell, bodies, pairs)

    # ------------------------------------------------------------------ frames and point Jacobians
    def _state(self, x: Array) -> dict[str, Any]:
        cell = self.cell
        q, pose, phi = x[:6], x[6:12], float(x[12])
        st: dict[str, Any] = {"x": x}
        if self._frames_used & set(_LINK):
            F = cell.robot.frames(q)                                  # (7, 4, 4) in the robot base
            Fw = cell.T_world_robot @ F
            st["robot"] = Fw
        T_top = cell.T_world_platform @ T_from_pose(pose)
        st["top"] = T_top
        Rz = np.eye(4)
        Rz[:3, :3] = rot_z(phi)
        st["spindle"] = T_top @ Rz
        st["mandrel"] = st["spindle"] @ cell.T_top_mandrel
        st["E"] = cell.T_world_platform[:3, :3] @ euler_zyx_rate_matrix(pose)
        return st

    def _frame(self, st: dict[str, Any], frame: str) -> Array:
        if frame == "world":
            return np.eye(4)
        if frame in _LINK:
            T = st["robot"][_LINK[frame]]
            return T @ self.cell.T_flange_roller if frame == "roller" else T
        return st[frame]

    def _point_jacobian(self, st: dict[str, Any], frame: str, p: Array) -> Array:
        """``(3, 13)`` velocity of the world point ``p`` fixed to ``frame`` per unit joint rate."""
        J = np.zeros((3, N_JOINTS))
        if frame == "world":
            return J
        if frame in _LINK:
            k = _LINK[frame]
            Fw = st["robot"]
            n = min(k + 1, 6)
            z = Fw[:n, :3, 2]
            o = Fw[:n, :3, 3]
            J[:, :n] = np.cross(z, p - o).T
            return J
        c = st["top"][:3, 3]
        J[:, 6:9] = self.cell.T_world_platform[:3, :3]
        J[:, 9:12] = -skew(p - c) @ st["E"]
        if frame in ("spindle", "mandrel"):
            J[:, 12] = np.cross(st["top"][:3, 2], p - c)
        return J

    # ------------------------------------------------------------------ distances
    def _mesh_pair(self, mesh: CollisionBody, T_m: Array, conv: CollisionBody,
                   T_c: Array) -> tuple[float, Array, Array, Array]:
        """Signed distance mesh -> convex: ``(d, p_mesh, p_convex, n)`` (world) with ``d = n · (p_convex - p_mesh)``
        and ``n`` the unit normal from the mesh to the convex body (outward at the mesh)."""
        solid = mesh._solid
        assert solid is not None
        R_m, t_m = T_m[:3, :3], T_m[:3, 3]
        T_mc = np.eye(4)
        T_mc[:3, :3] = R_m.T @ T_c[:3, :3]
        T_mc[:3, 3] = R_m.T @ (T_c[:3, 3] - t_m)                  # the convex body in the mesh frame
        d, pm, pc, tri = solid.query_convex(conv, T_mc)
        n_out = solid.pseudo_normal(tri, pm)
        if d > 0.0 and n_out @ (pc - pm) >= 0.0:
            return d, R_m @ pm + t_m, R_m @ pc + t_m, R_m @ ((pc - pm) / d)
        # penetrating (crossing the surface or entirely inside): the deepest sample point of the convex body
        S = conv.samples @ T_mc[:3, :3].T + T_mc[:3, 3]
        depth, surf = solid.depths(S)
        k = int(np.argmax(depth))
        if depth[k] <= 0.0:                                        # crossing between the samples
            return min(d, 0.0), R_m @ pm + t_m, R_m @ pc + t_m, R_m @ n_out
        n = (surf[k] - S[k]) / depth[k]
        return -float(depth[k]), R_m @ surf[k] + t_m, R_m @ S[k] + t_m, R_m @ n

    def pair_distance(self, x: ArrayLike, pair: tuple[str, str] | int, gradient: bool = True,
                      _st: dict[str, Any] | None = None) -> PairDistance:
        """Signed distance of one pair (by names or index in :attr:`pairs`) at ``x (13,)``."""
        x = _check_x(x)
        if isinstance(pair, (int, np.integer)):
            if not 0 <= int(pair) < len(self.pairs):
                raise InvalidInputError(f"pair index {pair} out of range 0..{len(self.pairs) - 1}")
            pair = self.pairs[int(pair)]
        names = tuple(pair)
        for n in names:
            if n not in self.bodies:
                raise InvalidInputError(f"unknown body {n!r}; bodies are {', '.join(self.bodies)}")
        st = self._state(x) if _st is None else _st
        A, B = (self.bodies[n] for n in names)
        T_a = self._frame(st, A.frame) @ A.T_frame_body
        T_b = self._frame(st, B.frame) @ B.T_frame_body
        if A.kind == "mesh":
            d, pa, pb, n = self._mesh_pair(A, T_a, B, T_b)
        elif B.kind == "mesh":
            d, pb, pa, n = self._mesh_pair(B, T_b, A, T_a)
            n = -n
        else:
            res = coal.DistanceResult()
            d = float(coal.distance(A.geometry, _tf(T_a), B.geometry, _tf(T_b), self._req, res))
            pa, pb, n = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2()), np.array(res.normal)
        g = None
        if gradient:
            g = n @ (self._point_jacobian(st, B.frame, pb) - self._point_jacobian(st, A.frame, pa))
        return PairDistance(names, float(d), pa, pb, n, g)  # type: ignore[arg-type]

    def distances(self, x: ArrayLike, gradient: bool = True) -> Clearance:
        """Signed distances of every pair in :attr:`pairs` at ``x (13,)``."""
        x = _check_x(x)
        st = self._state(x)
        out = [self.pair_distance(x, pr, gradient, st) for pr in self.pairs]
        P = len(out)
        grad = np.stack([o.gradient for o in out]) if gradient and P else np.zeros((P, N_JOINTS))
        return Clearance(self.pairs, np.array([o.distance for o in out]), np.array([o.point_a for o in out]).reshape(P, 3),
                         np.array([o.point_b for o in out]).reshape(P, 3), np.array([o.normal for o in out]).reshape(P, 3),
                         grad)

    def clearance_margins(self, x: ArrayLike, minimum: float = 0.01) -> Margin:
        """Rows ``clearance_<a>_<b>`` = signed distance - ``minimum`` [m] with gradients (the NLP/QP form)."""
        c = self.distances(x, gradient=True)
        return Margin(c.distance - minimum, c.gradient, tuple(f"clearance_{a}_{b}" for a, b in self.pairs))

    def check(self, X: ArrayLike, minimum: float = 0.0) -> ClearanceReport:
        """Signed distances of every pair at each waypoint ``X (M, 13)``; colliding where below ``minimum`` [m]."""
        X = as_array(X, "X", (N_JOINTS,)).reshape(-1, N_JOINTS)
        D = np.array([self.distances(x, gradient=False).distance for x in X]).reshape(len(X), len(self.pairs))
        if D.shape[1] == 0:
            raise InvalidInputError("check: the model has no pairs to check")
        worst = np.argmin(D, axis=1)
        mind = D[np.arange(len(X)), worst]
        coll = mind < minimum
        first = int(np.argmax(coll)) if coll.any() else None
        return ClearanceReport(self.pairs, D, mind, worst, coll, first)

    def clearance_function(self, minimum: float = 0.01, name: str = "clearance") -> ca.Function:
        """CasADi ``Function`` ``x (13) -> clearance margins (P)`` [m] with an exact Jacobian (a Callback around
        :meth:`clearance_margins`; keep the returned object alive while it is used)."""
        return _ClearanceCallback(name, self, float(minimum))


def _check_x(x: ArrayLike) -> Array:
    x = as_array(x, "x", (N_JOINTS,))
    if x.shape != (N_JOINTS,):
        raise InvalidInputError(f"x: expected the 13 cell joints, shape (13,), got {x.shape}")
    return x


class _ClearanceCallback(ca.Callback):
    def __init__(self, name: str, model: CollisionModel, minimum: float, opts: dict | None = None):
        ca.Callback.__init__(self)
        self.model, self.minimum = model, minimum
        self._jac: _ClearanceJacobian | None = None
        self.construct(name, {} if opts is None else opts)

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(N_JOINTS, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(len(self.model.pairs), 1)

    def eval(self, arg: list) -> list:
        return [self.model.clearance_margins(np.array(arg[0]).ravel(), self.minimum).value]

    def has_jacobian(self, *args: Any) -> bool:
        return True

    def get_jacobian(self, name: str, inames: list, onames: list, opts: dict) -> ca.Function:
        self._jac = _ClearanceJacobian(name, self.model, self.minimum, opts)
        return self._jac


class _ClearanceJacobian(ca.Callback):
    def __init__(self, name: str, model: CollisionModel, minimum: float, opts: dict):
        ca.Callback.__init__(self)
        self.model, self.minimum = model, minimum
        self.construct(name, opts)

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(N_JOINTS, 1) if i == 0 else ca.Sparsity.dense(len(self.model.pairs), 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(len(self.model.pairs), N_JOINTS)

    def eval(self, arg: list) -> list:
        return [self.model.clearance_margins(np.array(arg[0]).ravel(), self.minimum).gradient]
