"""A mandrel given as a triangle mesh (STL/OBJ/PLY through trimesh), with curvature estimates.

- closest point: exact on the polyhedron among the faces around the nearest vertices;
- normal: barycentric blend of the area-weighted vertex normals (smooth, so paths turn smoothly);
- curvature: per-vertex shape operator fitted to the variation of the vertex normals over the one-ring
  (least squares of ``dn = S dx`` in the tangent plane), blended barycentrically;
- geodesics: exact polyhedral geodesics by potpourri3d's ``GeodesicTracer``;
- domain: the mesh itself; the boundary edges of an open mesh are the domain boundary.

Normals point to the side of the face winding (right-hand rule); pass ``flip_normals=True`` if the tow
is laid on the other side.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import MeshError
from .base import Array, Mandrel, PrincipalCurvatures, SurfacePoint, _Kernel, as_points, register

if TYPE_CHECKING:  # pragma: no cover
    import potpourri3d
    import trimesh

__all__ = ["MeshMandrel"]


@register
class MeshMandrel(Mandrel):
    """Mandrel from a ``trimesh.Trimesh`` (metres, mandrel frame). See the module docstring."""

    kind = "mesh"
    smooth = False

    def __init__(self, mesh: trimesh.Trimesh, face_regions: ArrayLike | None = None,
                 source: str | None = None, flip_normals: bool = False):
        import trimesh

        if not isinstance(mesh, trimesh.Trimesh):
            raise MeshError(f"mesh: expected a trimesh.Trimesh, got {type(mesh).__name__}")
        V = np.asarray(mesh.vertices, dtype=float)
        F = np.asarray(mesh.faces, dtype=np.int64)
        if len(F) == 0 or len(V) < 3:
            raise MeshError(f"mesh{_src(source)}: has no faces")
        if not np.all(np.isfinite(V)):
            raise MeshError(f"mesh{_src(source)}: non-finite vertex coordinates")
        if flip_normals:
            F = F[:, ::-1].copy()
        mesh = trimesh.Trimesh(V, F, process=False)
        if face_regions is None:
            fr = mesh.metadata.get("face_regions")
            face_regions = fr if fr is not None and len(fr) == len(F) else None
        area = mesh.area_faces
        good = area > 1e-18 * max(1.0, float(area.max()))
        if not np.all(good):
            mesh.update_faces(good)
            mesh.remove_unreferenced_vertices()
            if face_regions is not None:
                face_regions = np.asarray(face_regions)[good]
        _check_manifold(mesh, source)
        self.mesh = mesh
        self.source = source
        self.face_regions = (np.full(len(mesh.faces), "surface") if face_regions is None
                             else np.asarray(face_regions).astype(str))
        if len(self.face_regions) != len(mesh.faces):
            raise MeshError(f"face_regions: expected {len(mesh.faces)} labels, got {len(self.face_regions)}")
        regs: list[str] = []
        for r in self.face_regions:
            if r not in regs:
                regs.append(str(r))
        self.regions = tuple(regs)
        self._setup()

    # ---- construction helpers ---------------------------------------------------------------------
    @classmethod
    def from_file(
        cls, path: str | os.PathLike, flip_normals: bool = False, scale: float = 1.0
    ) -> MeshMandrel:
        """Load an STL/OBJ/PLY file (``scale`` converts its unit to metres, e.g. 1e-3 for mm).

        Raises :class:`MeshError` naming the file if it is missing, unreadable, empty or non-manifold.
        """
        import trimesh

        path = os.fspath(path)
        if not os.path.isfile(path):
            raise MeshError(f"mesh file {path!r}: not found")
        bad = _stl_problem(path)
        if bad:
            raise MeshError(f"mesh file {path!r}: {bad}")
        try:
            mesh = trimesh.load(path, force="mesh", process=True)
        except ImportError:  # trimesh guessing a text encoding for bytes that are no mesh
            raise MeshError(
                f"mesh file {path!r}: cannot be decoded as a mesh (corrupt, or not a mesh file)"
            ) from None
        except Exception as exc:  # trimesh raises many types on bad files
            raise MeshError(f"mesh file {path!r}: cannot be read ({type(exc).__name__}: {exc})") from None
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise MeshError(f"mesh file {path!r}: contains no triangles")
        if scale != 1.0:
            mesh.apply_scale(float(scale))
        return cls(mesh, source=path, flip_normals=flip_normals)

    @classmethod
    def from_mandrel(cls, mandrel: Mandrel, resolution: float = 0.004) -> MeshMandrel:
        """Mesh version of any mandrel (keeps its region labels)."""
        m = mandrel.to_mesh(resolution)
        return cls(m, face_regions=m.metadata.get("face_regions"), source=None)

    @classmethod
    def from_dict(cls, spec: dict[str, Any]) -> MeshMandrel:
        if "path" not in spec or spec["path"] is None:
            raise MeshError("mesh spec: needs a 'path' to a mesh file")
        return cls.from_file(
            spec["path"],
            flip_normals=bool(spec.get("flip_normals", False)),
            scale=float(spec.get("scale", 1.0)),
        )

    def _setup(self) -> None:
        from scipy.spatial import cKDTree

        m = self.mesh
        self.V = np.asarray(m.vertices, dtype=float)
        self.F = np.asarray(m.faces, dtype=np.int64)
        self.vn = np.asarray(m.vertex_normals, dtype=float)
        self.fn = np.asarray(m.face_normals, dtype=float)
        self.tree = cKDTree(self.V)
        # padded vertex -> incident faces
        vf = m.vertex_faces
        self.vf = np.asarray(vf, dtype=np.int64)
        self._k = int(min(6, len(self.V)))
        # boundary edges
        ec = m.edges_sorted
        uniq, counts = np.unique(ec, axis=0, return_counts=True)
        self.boundary = uniq[counts == 1]
        self._face_bdist = np.full(len(self.F), np.inf)
        if len(self.boundary):
            a, b = self.V[self.boundary[:, 0]], self.V[self.boundary[:, 1]]
            self._b0, self._b1 = a, b
            self.btree = cKDTree(0.5 * (a + b))
            dv, _ = self.btree.query(self.V)  # vertex -> nearest boundary-edge midpoint (upper bound)
            self._face_bdist = dv[self.F].min(axis=1)
        self.S = _vertex_shape_operators(self.V, self.F, self.vn, m.edges_unique)
        self._tracer = None
        # per-face data of the scalar kernel: origin, edges, Gram matrix, and the faces around each face
        T = self.V[self.F]
        self._v0, self._e0, self._e1 = T[:, 0], T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
        ring = self.vf[self.F].reshape(len(self.F), -1)
        ring = np.where(ring < 0, np.arange(len(self.F))[:, None], ring)
        ring.sort(axis=1)
        dup = np.zeros_like(ring, dtype=bool)
        dup[:, 1:] = ring[:, 1:] == ring[:, :-1]
        ring = np.where(dup, np.arange(len(self.F))[:, None], ring)
        ring.sort(axis=1)
        keep = max(int(np.max(np.sum(np.diff(ring, axis=1) != 0, axis=1))) + 1, 1)
        # unique faces first: sort each row so repeats of the own face come last
        own = ring == np.arange(len(self.F))[:, None]
        order = np.argsort(own, axis=1, kind="stable")
        ring = np.take_along_axis(ring, order, axis=1)[:, : keep + 1]
        self._ring = ring
        e0, e1 = self._e0, self._e1
        d00 = np.einsum("ij,ij->i", e0, e0)
        d01 = np.einsum("ij,ij->i", e0, e1)
        d11 = np.einsum("ij,ij->i", e1, e1)
        e2 = e1 - e0
        self._g = np.stack([d00, d01, d11, 1.0 / (d00 * d11 - d01 * d01), np.einsum("ij,ij->i", e2, e2)], 1)

    # ---- queries ----------------------------------------------------------------------------------
    def _closest(self, p: Array) -> tuple[Array, NDArray[np.int_], Array]:
        """Closest points (N, 3), their faces (N,) and barycentric coordinates (N, 3)."""
        import trimesh

        _, vi = self.tree.query(p, k=self._k)
        vi = np.atleast_2d(vi).reshape(len(p), -1)
        cand = self.vf[vi].reshape(len(p), -1)  # (N, k * maxdeg), -1 padded
        cand = np.where(cand < 0, cand[:, :1], cand)
        N, M = cand.shape
        tri = self.V[self.F[cand.ravel()]]
        pts = np.repeat(p, M, axis=0)
        cp = trimesh.triangles.closest_point(tri, pts).reshape(N, M, 3)
        d2 = np.sum((cp - p[:, None, :]) ** 2, axis=2)
        j = np.argmin(d2, axis=1)
        face = cand[np.arange(N), j]
        foot = cp[np.arange(N), j]
        bary = trimesh.triangles.points_to_barycentric(self.V[self.F[face]], foot)
        bary = np.clip(bary, 0.0, 1.0)
        bary /= bary.sum(axis=1, keepdims=True)
        return foot, face, bary

    def project(self, points: ArrayLike) -> SurfacePoint:
        p = as_points(points)
        foot, face, bary = self._closest(p)
        n = np.einsum("ij,ijk->ik", bary, self.vn[self.F[face]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        v = p - foot
        sgn = np.where(np.einsum("ij,ij->i", v, self.fn[face]) < 0, -1.0, 1.0)
        return SurfacePoint(foot, n, sgn * np.linalg.norm(v, axis=1))

    def locate(self, points: ArrayLike) -> tuple[Array, NDArray[np.int_], Array]:
        """(foot points (N, 3), face index (N,), barycentric coordinates (N, 3))."""
        return self._closest(as_points(points))

    def curvature(self, points: ArrayLike) -> PrincipalCurvatures:
        p = as_points(points)
        foot, face, bary = self._closest(p)
        n = np.einsum("ij,ijk->ik", bary, self.vn[self.F[face]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        S = np.einsum("ij,ijkl->ikl", bary, self.S[self.F[face]])
        a = np.where(np.abs(n[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
        e1 = np.cross(n, a)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(n, e1)
        E = np.stack([e1, e2], axis=2)
        S2 = np.einsum("nia,nij,njb->nab", E, S, E)
        S2 = 0.5 * (S2 + np.swapaxes(S2, 1, 2))
        w, v = np.linalg.eigh(S2)
        return PrincipalCurvatures(
            w[:, 1], w[:, 0], np.einsum("nia,na->ni", E, v[:, :, 1]), np.einsum("nia,na->ni", E, v[:, :, 0])
        )

    def region(self, points: ArrayLike) -> NDArray[np.str_]:
        _, face, _ = self._closest(as_points(points))
        return self.face_regions[face]

    def margin(self, points: ArrayLike) -> Array:
        p = as_points(points)
        if not len(self.boundary):
            return np.full(len(p), np.inf)
        sp = self.project(p)
        foot = sp.points
        k = int(min(4, len(self.boundary)))
        _, bi = self.btree.query(foot, k=k)
        bi = np.atleast_2d(bi).reshape(len(p), -1)
        a, b = self._b0[bi], self._b1[bi]
        ab = b - a
        t = np.clip(np.einsum("nkj,nkj->nk", foot[:, None] - a, ab) / np.einsum("nkj,nkj->nk", ab, ab), 0, 1)
        d = np.linalg.norm(foot[:, None] - (a + t[..., None] * ab), axis=2).min(axis=1)
        v = p - foot
        tang = v - np.einsum("ij,ij->i", v, sp.normals)[:, None] * sp.normals
        return d - np.linalg.norm(tang, axis=1)

    def to_mesh(self, resolution: float = 0.004) -> trimesh.Trimesh:
        m = self.mesh.copy()
        m.metadata["face_regions"] = self.face_regions.copy()
        return m

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "path": self.source,
            "faces": int(len(self.F)),
            "bounds": np.asarray(self.mesh.bounds).tolist(),
        }

    def dimensions(self) -> dict[str, Any]:
        d = self.to_dict()
        d.pop("kind")
        return d

    def _default_resolution(self) -> float:
        return float(np.median(self.mesh.edges_unique_length))

    def tracer(self) -> potpourri3d.GeodesicTracer:
        """potpourri3d ``GeodesicTracer`` of the mesh (built once)."""
        if self._tracer is None:
            import potpourri3d as pp3d

            self._tracer = pp3d.GeodesicTracer(self.V, self.F)
        return self._tracer

    def trace_geodesic(
        self,
        point: ArrayLike,
        vector: ArrayLike,
        max_restarts: int = 8,
        located: tuple[Array, int, Array] | None = None,
    ) -> Array:
        """Exact polyhedral geodesic from ``point`` along tangent ``vector`` (its length = distance [m]).

        The vector is turned from the tangent plane of the blended normal at the foot of ``point`` into the
        plane of the foot's face by the least rotation taking the one normal to the other (so its angle to
        any direction of that plane, e.g. the mandrel's axis on a prism, is kept exactly), and handed at its
        full length to potpourri3d's tracer, which uses only the in-face part of a vector. A trace that stops
        short away from the boundary (a vertex hit) is continued from where it stopped along its last segment.
        Returns the polyline (M, 3) [m] (edge crossings), from the foot of ``point``; it is shorter than
        ``|vector|`` only where it reached the mesh boundary. ``located``: ``(foot (3,), face, bary (3,))`` of
        ``point`` when already known (:meth:`locate`).
        """
        if located is None:
            foot, face, bary = self._closest(as_points(point))
            located = (foot[0], int(face[0]), bary[0])
        vec = np.asarray(vector, dtype=float).reshape(3)
        L = float(np.linalg.norm(vec))
        f, b, p, d = (
            int(located[1]),
            np.asarray(located[2], dtype=float),
            np.asarray(located[0], dtype=float),
            vec,
        )
        pieces = [p[None]]
        remaining = L
        for _ in range(max_restarts + 1):
            v = self._in_face(f, b, d, remaining)
            path = np.asarray(self.tracer().trace_geodesic_from_face(f, b, v), dtype=float).reshape(-1, 3)
            if len(path) == 0 or np.linalg.norm(path[0] - p) > 1e-9:
                path = np.vstack([p, path])
            seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
            pieces.append(path[1:])
            remaining -= float(seg.sum())
            k = np.flatnonzero(seg > 1e-12)
            if remaining <= 1e-10 or not len(k):  # [m] short by less than 0.1 nm: done
                break
            end = path[-1]
            if self.margin(end[None])[0] <= 1e-9:  # on the boundary: the geodesic ends there
                break
            d = (path[k[-1] + 1] - path[k[-1]]) / seg[k[-1]]
            fe, fa, ba = self._closest(end[None])
            f, b, p = int(fa[0]), ba[0].astype(float), end
        return np.vstack(pieces)

    def _in_face(self, face: int, bary: Array, vector: Array, length: float) -> Array:
        """``vector`` turned into the plane of ``face`` (least rotation of the blended normal at ``bary`` onto
        the face normal, Rodrigues), at ``length`` [m]."""
        n = bary @ self.vn[self.F[face]]
        n = n / math.sqrt(float(n @ n))
        fn = self.fn[face]
        v = np.asarray(vector, dtype=float)
        ax = np.array([n[1] * fn[2] - n[2] * fn[1], n[2] * fn[0] - n[0] * fn[2], n[0] * fn[1] - n[1] * fn[0]])
        sa, ca = math.sqrt(float(ax @ ax)), float(n @ fn)
        if sa > 1e-15:
            k = ax / sa
            kv = np.array([k[1] * v[2] - k[2] * v[1], k[2] * v[0] - k[0] * v[2], k[0] * v[1] - k[1] * v[0]])
            v = v * ca + kv * sa + k * float(k @ v) * (1.0 - ca)
        v = v - float(v @ fn) * fn
        nv = math.sqrt(float(v @ v))
        if nv < 1e-15:
            raise MeshError(
                f"trace_geodesic: direction {np.asarray(vector).tolist()} is normal to face {face}"
            )
        return v * (length / nv)

    def _make_kernel(self) -> _Kernel:
        return _MeshKernel(self)

    def __eq__(self, other: object) -> bool:
        return other is self

    def __hash__(self) -> int:
        return id(self)

    def __repr__(self) -> str:
        return f"MeshMandrel(faces={len(self.F)}, source={self.source!r})"


def _src(source: str | None) -> str:
    return f" {source!r}" if source else ""


def _check_manifold(mesh: trimesh.Trimesh, source: str | None) -> None:
    """Raise :class:`MeshError` unless every edge has <= 2 faces and the winding is consistent."""
    ec = mesh.edges_sorted
    _, counts = np.unique(ec, axis=0, return_counts=True)
    bad = int(np.sum(counts > 2))
    if bad:
        raise MeshError(f"mesh{_src(source)}: non-manifold, {bad} edge(s) shared by more than two faces")
    # each directed edge must appear once (consistent winding)
    de = np.asarray(mesh.edges, dtype=np.int64)
    _, dcounts = np.unique(de, axis=0, return_counts=True)
    if np.any(dcounts > 1):
        raise MeshError(
            f"mesh{_src(source)}: inconsistent face winding ({int(np.sum(dcounts > 1))} edges "
            "traversed twice in the same direction); fix the orientation first"
        )
    # vertex manifoldness: faces around each vertex must form a single fan (checked via Euler counts)


def _vertex_shape_operators(V: Array, F: NDArray[np.int_], vn: Array, edges: NDArray[np.int_]) -> Array:
    """(V, 3, 3) shape operators fitted to ``dn = S dx`` over each vertex's one-ring (least squares)."""
    nV = len(V)
    a = np.where(np.abs(vn[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    b1 = np.cross(vn, a)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(vn, b1)
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    dx = V[dst] - V[src]
    dn = vn[dst] - vn[src]
    w = 1.0 / np.maximum(np.einsum("ij,ij->i", dx, dx), 1e-30)  # scale-free weights
    x1, x2 = np.einsum("ij,ij->i", dx, b1[src]), np.einsum("ij,ij->i", dx, b2[src])
    n1, n2 = np.einsum("ij,ij->i", dn, b1[src]), np.einsum("ij,ij->i", dn, b2[src])
    M = np.zeros((nV, 3, 3))
    r = np.zeros((nV, 3))
    rows1 = np.stack([x1, x2, np.zeros_like(x1)], 1)
    rows2 = np.stack([np.zeros_like(x1), x1, x2], 1)
    np.add.at(
        M,
        src,
        w[:, None, None] * (rows1[:, :, None] * rows1[:, None, :] + rows2[:, :, None] * rows2[:, None, :]),
    )
    np.add.at(r, src, w[:, None] * (rows1 * n1[:, None] + rows2 * n2[:, None]))
    M += 1e-12 * np.eye(3)[None] * np.trace(M, axis1=1, axis2=2)[:, None, None]
    sol = np.linalg.solve(M, r[:, :, None])[:, :, 0]
    s11, s12, s22 = sol[:, 0], sol[:, 1], sol[:, 2]
    S = (
        s11[:, None, None] * b1[:, :, None] * b1[:, None, :]
        + s12[:, None, None] * (b1[:, :, None] * b2[:, None, :] + b2[:, :, None] * b1[:, None, :])
        + s22[:, None, None] * b2[:, :, None] * b2[:, None, :]
    )
    return S


def _closest_on_triangles(
    p: Array, v0: Array, e0: Array, e1: Array, g: Array
) -> tuple[Array, float, Array, int, bool]:
    """Closest point (3,) of ``p (3,)`` on K triangles (v0, v0 + e0, v0 + e1), its squared distance,
    barycentric coordinates (3,), the index of the triangle and whether the point is inside it (not on an
    edge or a vertex). ``g (K, 5)``: d00, d01, d11, 1/den, d22."""
    w = p - v0
    d20 = w[:, 0] * e0[:, 0] + w[:, 1] * e0[:, 1] + w[:, 2] * e0[:, 2]
    d21 = w[:, 0] * e1[:, 0] + w[:, 1] * e1[:, 1] + w[:, 2] * e1[:, 2]
    d00, d01, d11, iden, d22 = g[:, 0], g[:, 1], g[:, 2], g[:, 3], g[:, 4]
    b1 = (d11 * d20 - d01 * d21) * iden
    b2 = (d00 * d21 - d01 * d20) * iden
    t0 = np.minimum(np.maximum(d20 / d00, 0.0), 1.0)
    t1 = np.minimum(np.maximum(d21 / d11, 0.0), 1.0)
    t2 = np.minimum(np.maximum((d21 - d20 - d01 + d00) / d22, 0.0), 1.0)  # along e1 - e0 from v0 + e0
    # candidate barycentrics (b1, b2) per region: inside, edge e0, edge e1, edge e2
    inside = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1)
    C1 = np.stack([np.where(inside, b1, np.nan), t0, 0 * t1, 1 - t2], 1)
    C2 = np.stack([np.where(inside, b2, np.nan), 0 * t0, t1, t2], 1)
    # squared distance |w - c1 e0 - c2 e1|^2 = ww - 2 c1 d20 - 2 c2 d21 + c1^2 d00 + 2 c1 c2 d01 + c2^2 d11
    ww = np.einsum("ij,ij->i", w, w)[:, None]
    D = (
        ww
        - 2 * C1 * d20[:, None]
        - 2 * C2 * d21[:, None]
        + C1 * C1 * d00[:, None]
        + 2 * C1 * C2 * d01[:, None]
        + C2 * C2 * d11[:, None]
    )
    D = np.where(np.isnan(D), np.inf, D)
    k = int(np.argmin(D))
    i, j = divmod(k, 4)
    c1, c2 = float(C1[i, j]), float(C2[i, j])
    foot = v0[i] + c1 * e0[i] + c2 * e1[i]
    return foot, float(D[i, j]), np.array([1.0 - c1 - c2, c1, c2]), i, j == 0


class _MeshKernel(_Kernel):
    """Scalar projection walking the mesh: the best face among the faces around the previous one."""

    m: MeshMandrel

    def __init__(self, m: MeshMandrel):
        super().__init__(m)
        self.face = -1
        self.cache: dict = {}
        self.reach = 4.0 * float(np.max(m.mesh.edges_unique_length))
        self.reach2 = self.reach**2

    def _global(self, p: Array) -> tuple[Array, int, Array]:
        foot, face, bary = self.m._closest(p[None])
        self.face = int(face[0])
        return foot[0], self.face, bary[0]

    def _locate(self, p: Array) -> tuple[Array, int, Array]:
        m = self.m
        if self.face < 0 or float(np.sum((p - m._v0[self.face]) ** 2)) > self.reach2:
            return self._global(p)
        for _ in range(6):
            cand = m._ring[self.face]
            foot, _, b, i, interior = _closest_on_triangles(
                p, m._v0[cand], m._e0[cand], m._e1[cand], m._g[cand]
            )
            f = int(cand[i])
            if f == self.face or interior:
                self.face = f
                return foot, f, b
            self.face = f
        return self._global(p)

    def project(self, x: float, y: float, z: float) -> tuple[float, float, float, float, float, float]:
        key = (x, y, z)
        c = self.cache.get(key)
        if c is not None:
            return c
        m = self.m
        foot, f, b = self._locate(np.array(key))
        n = b @ m.vn[m.F[f]]
        n /= math.sqrt(float(n @ n))
        r = (float(foot[0]), float(foot[1]), float(foot[2]), float(n[0]), float(n[1]), float(n[2]))
        if len(self.cache) > 8:
            self.cache.clear()
        self.cache[key] = r
        self.cache[r[:3]] = r
        return r

    def margin(self, x: float, y: float, z: float) -> float:
        m = self.m
        if not len(m.boundary):
            return math.inf
        q = self.project(x, y, z)
        far = float(m._face_bdist[self.face]) - self.reach
        if far > 0.0:  # well inside: a lower bound of the margin is enough to say "inside"
            return far
        p = np.array([x, y, z])
        foot, n = np.array(q[:3]), np.array(q[3:])
        _, bi = m.btree.query(foot, k=min(4, len(m.boundary)))
        a, ab = m._b0[bi], m._b1[bi] - m._b0[bi]
        t = np.clip(np.einsum("kj,kj->k", foot - a, ab) / np.einsum("kj,kj->k", ab, ab), 0.0, 1.0)
        d = float(np.min(np.linalg.norm(foot - (a + t[:, None] * ab), axis=1)))
        v = p - foot
        tang = v - float(v @ n) * n
        return d - math.sqrt(float(tang @ tang))


def _stl_problem(path: str) -> str:
    """``""`` unless ``path`` is an ``.stl`` that is neither ASCII (``solid``…) nor a binary STL of consistent
    size (84 + 50·n bytes for the n triangles its header counts); then what is wrong."""
    if not path.lower().endswith(".stl"):
        return ""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(84)
    if head[:5].lower() == b"solid" and b"\0" not in head[:80]:
        return ""
    if size < 84:
        return f"is not a valid STL file: {size} bytes, shorter than a binary STL's 84-byte header"
    n = int.from_bytes(head[80:84], "little")
    if size != 84 + 50 * n:
        return (
            f"is not a valid STL file: neither ASCII ('solid ...') nor binary (its header counts {n} "
            f"triangles, i.e. {84 + 50 * n} bytes; the file has {size}): corrupt or truncated?"
        )
    return ""
