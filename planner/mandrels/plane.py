"""Flat rectangular mandrel in the plane z = 0, centred on the origin, normal +z."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .base import (
    SOLID_MESH_STEP,
    Array,
    Mandrel,
    PrincipalCurvatures,
    SurfacePoint,
    _Kernel,
    as_points,
    positive,
    register,
)

if TYPE_CHECKING:  # pragma: no cover
    import trimesh

    from .base import ReferenceField

__all__ = ["Plane"]


@register
class Plane(Mandrel):
    """Rectangle |x| <= size_x / 2, |y| <= size_y / 2 in z = 0 [m]; normal +z; zero curvature."""

    kind = "plane"

    def __init__(self, size_x: float = 0.3, size_y: float = 0.3):
        self.size_x = positive(size_x, "size_x")
        self.size_y = positive(size_y, "size_y")

    def project(self, points: ArrayLike) -> SurfacePoint:
        p = as_points(points)
        foot = p.copy()
        foot[:, 2] = 0.0
        n = np.zeros_like(p)
        n[:, 2] = 1.0
        return SurfacePoint(foot, n, p[:, 2].copy())

    def curvature(self, points: ArrayLike) -> PrincipalCurvatures:
        p = as_points(points)
        z = np.zeros(len(p))
        d1 = np.tile([1.0, 0.0, 0.0], (len(p), 1))
        d2 = np.tile([0.0, 1.0, 0.0], (len(p), 1))
        return PrincipalCurvatures(z, z.copy(), d1, d2)

    def to_solid(self, T_mandrel_geometry: ArrayLike | None = None,
                 step: float = SOLID_MESH_STEP) -> trimesh.Trimesh | None:
        """``None``: a plane bounds no solid (no side of it is the inside)."""
        return None

    def region(self, points: ArrayLike) -> NDArray[np.str_]:
        return np.full(len(as_points(points)), "surface")

    def margin(self, points: ArrayLike) -> Array:
        p = as_points(points)
        return np.minimum(self.size_x / 2 - np.abs(p[:, 0]), self.size_y / 2 - np.abs(p[:, 1]))

    def to_mesh(self, resolution: float = 0.004) -> trimesh.Trimesh:
        import trimesh

        nx = max(1, math.ceil(self.size_x / resolution))
        ny = max(1, math.ceil(self.size_y / resolution))
        x = np.linspace(-self.size_x / 2, self.size_x / 2, nx + 1)
        y = np.linspace(-self.size_y / 2, self.size_y / 2, ny + 1)
        X, Y = np.meshgrid(x, y, indexing="ij")
        V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
        i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        a = (i * (ny + 1) + j).ravel()
        b, c, d = a + (ny + 1), a + (ny + 1) + 1, a + 1
        F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        mesh = trimesh.Trimesh(V, F, process=False)
        mesh.metadata["face_regions"] = np.full(len(F), "surface")
        return mesh

    def default_reference(self, point: ArrayLike | None = None) -> ReferenceField:
        from .base import FixedReference

        return FixedReference([1.0, 0.0, 0.0])

    def to_dict(self) -> dict:
        return {"kind": self.kind, "size_x": self.size_x, "size_y": self.size_y}

    def _make_kernel(self) -> _Kernel:
        return _PlaneKernel(self)


class _PlaneKernel(_Kernel):
    def __init__(self, m: Plane):
        super().__init__(m)
        self.hx, self.hy = m.size_x / 2, m.size_y / 2

    def project(self, x: float, y: float, z: float) -> tuple[float, float, float, float, float, float]:
        return (x, y, 0.0, 0.0, 0.0, 1.0)

    def margin(self, x: float, y: float, z: float) -> float:
        return min(self.hx - abs(x), self.hy - abs(y))
