"""The mandrel interface: closest point, normal, principal curvatures, regions, domain, sampling, mesh.

Conventions (every mandrel):
- all geometry is expressed in the **mandrel frame** [m]; surfaces of revolution have their axis along
  the frame's z and start at z = 0;
- the unit normal ``n`` points **outward**, to the side where the roller lays the tow;
- principal curvatures are the eigenvalues of the shape operator ``S = dn/dx`` restricted to the
  tangent plane: **positive where the surface is convex** (bends away from ``n``): a sphere of radius R
  has k1 = k2 = 1/R, a cylinder k1 = 1/R, k2 = 0. The normal curvature along a unit tangent ``t`` is
  ``t^T S t = k1 (t.d1)^2 + k2 (t.d2)^2`` (Euler);
- the **domain** is the part of the surface that exists (e.g. 0 <= z <= L on a cylinder);
  :meth:`Mandrel.margin` is positive inside it, zero on its boundary and approximates the distance to it
  near the boundary (+inf on closed surfaces);
- **regions** label parts of the surface (``"rim"``/``"fillet"``/``"shell"`` on a bowl, branches
  ``"A"``, ``"B"``, ``"C"`` and ``"junction"`` on the Y-shape, ``"surface"`` otherwise).

Vectorised methods take ``(N, 3)`` (or ``(3,)``) points; ``kernel()`` gives the scalar
fast path that the path marchers use (pure-Python floats, one point at a time).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics.transforms import as_array

from ..errors import MandrelError

if TYPE_CHECKING:  # pragma: no cover
    import trimesh

Array = NDArray[np.float64]
#: [m] edge length of the mesh :meth:`Mandrel.to_solid` closes (inscribed: distances to it exceed those to the
#: surface by at most the chord sagitta, edge^2 / (8 r): 0.25 mm on a 50 mm radius)
SOLID_MESH_STEP = 0.01

__all__ = [
    "SOLID_MESH_STEP",
    "Array",
    "FixedReference",
    "Mandrel",
    "PrincipalCurvatures",
    "ReferenceField",
    "SurfacePoint",
    "SurfaceSample",
    "as_points",
    "mandrel_from_dict",
    "positive",
    "register",
]


class SurfacePoint(NamedTuple):
    """Closest points on a mandrel."""

    points: Array
    """(N, 3) foot points on the surface, mandrel frame [m]."""
    normals: Array
    """(N, 3) unit outward normals at the foot points."""
    distance: Array
    """(N,) signed distance of the query point from the surface [m], positive on the normal side."""


class PrincipalCurvatures(NamedTuple):
    """Principal curvatures and directions (convex = positive), ``k1 >= k2``."""

    k1: Array
    """(N,) larger principal curvature [1/m]."""
    k2: Array
    """(N,) smaller principal curvature [1/m]."""
    d1: Array
    """(N, 3) unit principal direction of ``k1`` (tangent to the surface)."""
    d2: Array
    """(N, 3) unit principal direction of ``k2``."""

    def shape_operator(self) -> Array:
        """(N, 3, 3) ``S = k1 d1 d1^T + k2 d2 d2^T`` [1/m] (zero along the normal)."""
        return (self.k1[:, None, None] * self.d1[:, :, None] * self.d1[:, None, :]
                + self.k2[:, None, None] * self.d2[:, :, None] * self.d2[:, None, :])

    def normal_curvature(self, directions: ArrayLike) -> Array:
        """(N,) normal curvature ``t^T S t`` [1/m] along unit tangent ``directions (N, 3)`` (Euler)."""
        t = np.asarray(directions, dtype=float)
        c1 = np.einsum("ij,ij->i", t, self.d1)
        c2 = np.einsum("ij,ij->i", t, self.d2)
        return self.k1 * c1**2 + self.k2 * c2**2

    @property
    def gaussian(self) -> Array:
        """(N,) Gaussian curvature k1 k2 [1/m^2]."""
        return self.k1 * self.k2

    @property
    def mean(self) -> Array:
        """(N,) mean curvature (k1 + k2) / 2 [1/m]."""
        return 0.5 * (self.k1 + self.k2)


class SurfaceSample(NamedTuple):
    """Area-uniform random samples of a mandrel's domain."""

    points: Array
    """(N, 3) points on the surface [m]."""
    normals: Array
    """(N, 3) unit outward normals."""
    regions: NDArray[np.str_]
    """(N,) region labels."""


def as_points(points: ArrayLike, name: str = "points") -> Array:
    """``(3,)`` or ``(N, 3)`` -> ``(N, 3)`` float array; raises :class:`MandrelError` naming ``name``."""
    try:
        p = as_array(points, name, (3,))
    except ValueError as exc:
        raise MandrelError(str(exc)) from None
    return p.reshape(-1, 3)


def positive(value: float, name: str, allow_zero: bool = False) -> float:
    """Validate a dimension [m]: finite and > 0 (or >= 0); raises :class:`MandrelError` naming it."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MandrelError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise MandrelError(f"{name}: must be {'>= 0' if allow_zero else '> 0'} [m], got {value!r}")
    return v


class ReferenceField:
    """A field of reference directions (N, 3) in the mandrel frame, used by constant-angle paths.

    ``field(points)`` is vectorised; ``field.at(x, y, z)`` is the scalar fast path. The direction need
    not be tangent: the path planner projects it onto the tangent plane.
    """

    def __call__(self, points: ArrayLike) -> Array:  # pragma: no cover - interface
        p = as_points(points)
        return np.array([self.at(*q) for q in p])

    def at(self, x: float, y: float, z: float) -> tuple[float, float, float]:  # pragma: no cover
        raise NotImplementedError


class FixedReference(ReferenceField):
    """The same reference direction everywhere (unit vector, mandrel frame)."""

    def __init__(self, direction: ArrayLike):
        d = np.asarray(direction, dtype=float).reshape(3)
        nrm = float(np.linalg.norm(d))
        if not np.all(np.isfinite(d)) or nrm < 1e-12:
            raise MandrelError(f"reference direction: must be a finite non-zero 3-vector, got {direction!r}")
        self.direction = d / nrm
        self._t = tuple(float(v) for v in self.direction)

    def __call__(self, points: ArrayLike) -> Array:
        p = as_points(points)
        return np.broadcast_to(self.direction, p.shape).copy()

    def at(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        return self._t  # type: ignore[return-value]

    def __repr__(self) -> str:
        return f"FixedReference({self.direction.tolist()})"


class _Kernel:
    """Scalar fast path: ``project(x, y, z) -> (px, py, pz, nx, ny, nz)``, ``margin(x, y, z)``.

    The default wraps the vectorised methods; mandrels override it with pure-Python code.
    """

    def __init__(self, mandrel: Mandrel):
        self.m = mandrel

    def project(self, x: float, y: float, z: float) -> tuple[float, float, float, float, float, float]:
        sp = self.m.project(np.array([[x, y, z]]))
        p, n = sp.points[0], sp.normals[0]
        return (float(p[0]), float(p[1]), float(p[2]), float(n[0]), float(n[1]), float(n[2]))

    def margin(self, x: float, y: float, z: float) -> float:
        return float(self.m.margin(np.array([[x, y, z]]))[0])

    def project_kn(self, x: float, y: float, z: float, tx: float, ty: float, tz: float):
        """(px, py, pz, nx, ny, nz, kn): projection and normal curvature along the tangent part of t."""
        sp, kn = self.m.normal_curvature(np.array([[x, y, z]]), np.array([[tx, ty, tz]]))
        p, n = sp.points[0], sp.normals[0]
        return (float(p[0]), float(p[1]), float(p[2]), float(n[0]), float(n[1]), float(n[2]), float(kn[0]))


_REGISTRY: dict[str, Callable[..., Mandrel]] = {}


def register(cls: type[Mandrel]) -> type[Mandrel]:
    """Class decorator: make ``cls`` buildable by :func:`mandrel_from_dict` under ``cls.kind``."""
    _REGISTRY[cls.kind] = cls
    return cls


def mandrel_from_dict(spec: dict[str, Any]) -> Mandrel:
    """Build a mandrel from :meth:`Mandrel.to_dict` output (lengths in [m]).

    Raises :class:`MandrelError` listing the valid kinds when ``spec["kind"]`` is unknown.
    """
    if not isinstance(spec, dict) or "kind" not in spec:
        raise MandrelError(f"mandrel spec: expected a dict with a 'kind' key, got {spec!r}")
    kind = spec["kind"]
    if kind not in _REGISTRY:
        raise MandrelError(f"mandrel spec: unknown kind {kind!r}; valid kinds: {sorted(_REGISTRY)}")
    return _REGISTRY[kind].from_dict(spec)  # type: ignore[attr-defined]


class Mandrel(abc.ABC):
    """A mandrel surface in its own frame. See the module docstring for the conventions."""

    kind: ClassVar[str] = "mandrel"
    regions: tuple[str, ...] = ("surface",)
    smooth: ClassVar[bool] = True
    """True for exact smooth surfaces (paths integrate with RK4); False for meshes (first order)."""

    # ---- geometry (vectorised) -------------------------------------------------------------------
    @abc.abstractmethod
    def project(self, points: ArrayLike) -> SurfacePoint:
        """Closest points (N, 3) [m], outward normals and signed distances of ``points (N, 3)``."""

    def normal(self, points: ArrayLike) -> Array:
        """(N, 3) unit outward normal at the projection of ``points``."""
        return self.project(points).normals

    @abc.abstractmethod
    def curvature(self, points: ArrayLike) -> PrincipalCurvatures:
        """Principal curvatures [1/m] and directions at the projection of ``points (N, 3)``."""

    @abc.abstractmethod
    def region(self, points: ArrayLike) -> NDArray[np.str_]:
        """(N,) region label of the projection of each point (see :attr:`regions`)."""

    @abc.abstractmethod
    def margin(self, points: ArrayLike) -> Array:
        """(N,) domain margin [m]: > 0 inside the domain, 0 on its boundary, < 0 beyond; +inf if closed.

        Evaluated at the query point itself (not its projection), extrapolated past the boundary, so
        that a step that leaves the domain is seen as a sign change.
        """

    @abc.abstractmethod
    def to_mesh(self, resolution: float = 0.004) -> trimesh.Trimesh:
        """Triangle mesh of the domain with edge length about ``resolution`` [m], normals outward.

        ``mesh.metadata["face_regions"]`` holds the (F,) region label of every face.
        """

    @abc.abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: ``{"kind": ..., <dimensions in m>}``; :func:`mandrel_from_dict` inverts
        it."""

    # ---- conveniences ----------------------------------------------------------------------------
    def dimensions(self) -> dict[str, float]:
        """The dimensions [m] (and angles [rad]) of :meth:`to_dict` without the kind."""
        d = dict(self.to_dict())
        d.pop("kind", None)
        return d

    @classmethod
    def from_dict(cls, spec: dict[str, Any]) -> Mandrel:
        """Inverse of :meth:`to_dict`."""
        kw = {k: v for k, v in spec.items() if k != "kind"}
        try:
            return cls(**kw)
        except TypeError as exc:
            raise MandrelError(f"{cls.kind} spec: {exc}") from None

    def normal_curvature(self, points: ArrayLike, directions: ArrayLike) -> tuple[SurfacePoint, Array]:
        """Projection of ``points (N, 3)`` and the normal curvature ``t^T S t`` [1/m] there along the
        tangential part of ``directions (N, 3)`` (normalised)."""
        sp = self.project(points)
        t = np.asarray(directions, dtype=float).reshape(-1, 3)
        t = t - np.einsum("ij,ij->i", t, sp.normals)[:, None] * sp.normals
        t = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)
        return sp, self.curvature(sp.points).normal_curvature(t)

    def default_reference(self, point: ArrayLike | None = None) -> ReferenceField:
        """Reference direction for constant-angle paths: the mandrel axis z (branch axis on a Y-shape)."""
        return FixedReference([0.0, 0.0, 1.0])

    def distance(self, points: ArrayLike) -> Array:
        """(N,) unsigned distance of ``points`` from the surface [m]."""
        return np.abs(self.project(points).distance)

    def sample(self, n: int, seed: int = 0, resolution: float | None = None) -> SurfaceSample:
        """``n`` area-uniform random points of the domain (from a fine mesh, projected exactly)."""
        if int(n) < 1:
            raise MandrelError(f"n: number of samples must be >= 1, got {n!r}")
        mesh = self.to_mesh(resolution or self._default_resolution())
        rng = np.random.default_rng(seed)
        area = mesh.area_faces
        face = rng.choice(len(area), size=int(n), p=area / area.sum())
        r1, r2 = rng.random(int(n)), rng.random(int(n))
        s1 = np.sqrt(r1)
        bary = np.stack([1 - s1, s1 * (1 - r2), s1 * r2], axis=1)
        pts = np.einsum("ij,ijk->ik", bary, mesh.triangles[face])
        sp = self.project(pts)
        return SurfaceSample(sp.points, sp.normals, self.region(sp.points))

    def export_mesh(self, path: str, resolution: float | None = None) -> str:
        """Write :meth:`to_mesh` to ``path`` (STL/OBJ/PLY by extension); returns the path."""
        mesh = self.to_mesh(resolution or self._default_resolution())
        mesh.export(path)
        return path

    def to_solid(
        self, T_mandrel_geometry: ArrayLike | None = None, step: float = SOLID_MESH_STEP
    ) -> trimesh.Trimesh | None:
        """The mandrel as a closed solid (for the collision model), in the mandrel (chuck) frame [m].

        Its mesh (:meth:`to_mesh`, edges about ``step`` [m]) placed by ``T_mandrel_geometry (4, 4)`` (the
        pose of this mandrel's frame in the chuck frame; identity when ``None``), with open boundary loops
        (the ends of a cylinder, cone or Y-shape branch) capped by fans. ``None`` when that gives no closed
        volume whose outside is the roller side (:meth:`normal`): a plane, a cap folded onto the surface
        (the bowl's flat rim), an open or inside-out mesh file.
        """
        import trimesh

        mesh = self.to_mesh(step)
        mesh = trimesh.Trimesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), process=True)
        n_surface = len(mesh.faces)
        centres, normals = mesh.triangles_center.copy(), mesh.face_normals.copy()
        if not mesh.is_watertight and not trimesh.repair.fill_holes(mesh, use_fan=True):
            return None
        if mesh.is_winding_consistent and mesh.volume < 0:  # wound inwards: outward is the other way
            mesh.invert()
            normals = -normals
        if not mesh.is_volume:
            return None
        if len(mesh.faces) > n_surface:  # caps: none may fold back onto the surface next to it
            adj, ang = mesh.face_adjacency, mesh.face_adjacency_angles
            across = (adj[:, 0] < n_surface) != (adj[:, 1] < n_surface)
            if np.any(ang[across] > np.deg2rad(170.0)):
                return None
        # the solid's outside must be the roller side of the surface
        if np.mean(np.einsum("ij,ij->i", normals, self.normal(centres)) > 0.0) < 0.99:
            return None
        if T_mandrel_geometry is not None:
            T = np.asarray(T_mandrel_geometry, dtype=float)
            if not np.allclose(T, np.eye(4)):
                mesh.apply_transform(T)
        return mesh

    def on_surface(self, points: ArrayLike, tol: float = 1e-6) -> NDArray[np.bool_]:
        """(N,) True where the point lies on the surface within ``tol`` [m] and inside the domain."""
        p = as_points(points)
        return (self.distance(p) <= tol) & (self.margin(p) >= -tol)

    def _default_resolution(self) -> float:
        return 0.004

    def kernel(self) -> _Kernel:
        """The scalar fast path of this mandrel (one point per call, plain floats; cached): what the path
        marchers use; it agrees with the vectorised methods."""
        k = self.__dict__.get("_kernel_cache")
        if k is None:
            k = self._make_kernel()
            self.__dict__["_kernel_cache"] = k
        return k

    def _make_kernel(self) -> _Kernel:
        return _Kernel(self)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.dimensions().items())
        return f"{type(self).__name__}({args})"

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.to_dict() == self.to_dict()

    def __hash__(self) -> int:
        return hash(repr(sorted(self.to_dict().items(), key=lambda kv: kv[0])))


def face_regions_of(mesh: trimesh.Trimesh) -> NDArray[np.str_]:
    """(F,) region labels stored by :meth:`Mandrel.to_mesh` (``"surface"`` if none)."""
    fr = mesh.metadata.get("face_regions") if hasattr(mesh, "metadata") else None
    if fr is None or len(fr) != len(mesh.faces):
        return np.full(len(mesh.faces), "surface")
    return np.asarray(fr)
