"""Collision bodies: simple convex shapes (``coal.Box``, ``coal.Capsule``, ``coal.Cylinder``, ``coal.Convex``
hulls) and closed triangle meshes, each fixed to one cell frame of :data:`FRAMES`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import coal
import numpy as np
from numpy.typing import ArrayLike

from kinematics.errors import InvalidInputError
from kinematics.transforms import as_array, check_transform

from ..margin import Array
from .mesh import _mesh_samples, _MeshSolid, surface_samples

__all__ = ["FRAMES", "CollisionBody"]

FRAMES = ("world", "link1", "link2", "link3", "link4", "link5", "link6", "flange", "roller", "top", "spindle",
          "mandrel")


def _T_or_eye(T: ArrayLike | None) -> Array:
    return np.eye(4) if T is None else np.asarray(T, float)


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
        object.__setattr__(
            self, "T_frame_body", check_transform(self.T_frame_body, f"{self.name}.T_frame_body")
        )

    def point_distance_lower_bound(self, P: Array) -> Array:
        """``(K,)`` lower bounds [m] of the distances from points ``P (K, 3)`` (body frame) to the body:
        exact for box, capsule and cylinder; the largest face-plane distance for a hull (exact in front of a
        face)."""
        if self.shape == "box":
            return np.linalg.norm(np.maximum(np.abs(P) - 0.5 * np.asarray(self.dims), 0.0), axis=1)
        if self.shape == "capsule":
            r, L = self.dims
            z = np.clip(P[:, 2], -0.5 * L, 0.5 * L)
            return np.maximum(np.sqrt(P[:, 0] ** 2 + P[:, 1] ** 2 + (P[:, 2] - z) ** 2) - r, 0.0)
        if self.shape == "cylinder":
            r, L = self.dims
            return np.hypot(
                np.maximum(np.hypot(P[:, 0], P[:, 1]) - r, 0.0), np.maximum(np.abs(P[:, 2]) - 0.5 * L, 0.0)
            )
        if len(self.planes):
            return np.maximum((P @ self.planes[:, :3].T - self.planes[:, 3]).max(axis=1), 0.0)
        return np.zeros(len(P))

    @classmethod
    def box(
        cls,
        name: str,
        frame: str,
        size: ArrayLike,
        T_frame_body: ArrayLike | None = None,
        sample_spacing: float = 2e-2,
    ) -> CollisionBody:
        """A box of edge lengths ``size (3,)`` [m] centred at ``T_frame_body``."""
        s = as_array(size, "size", (3,))
        if s.shape != (3,) or np.any(s <= 0):
            raise InvalidInputError(
                f"CollisionBody.box {name!r}: size must be 3 lengths > 0, got {s.tolist()}"
            )
        return cls(
            name,
            frame,
            _T_or_eye(T_frame_body),
            coal.Box(*s),
            "convex",
            surface_samples("box", s, sample_spacing),
            "box",
            tuple(float(v) for v in s),
        )

    @classmethod
    def capsule(
        cls,
        name: str,
        frame: str,
        radius: float,
        length: float,
        T_frame_body: ArrayLike | None = None,
        sample_spacing: float = 2e-2,
    ) -> CollisionBody:
        """A capsule along z of the body frame: segment ``length`` [m] centred at the origin, ``radius``
        [m]."""
        if not (radius > 0 and length > 0):
            raise InvalidInputError(f"CollisionBody.capsule {name!r}: radius and length must be > 0")
        return cls(
            name,
            frame,
            _T_or_eye(T_frame_body),
            coal.Capsule(radius, length),
            "convex",
            surface_samples("capsule", (radius, length), sample_spacing),
            "capsule",
            (radius, length),
        )

    @classmethod
    def cylinder(
        cls,
        name: str,
        frame: str,
        radius: float,
        length: float,
        T_frame_body: ArrayLike | None = None,
        sample_spacing: float = 2e-2,
    ) -> CollisionBody:
        """A cylinder along z of the body frame, centred at the origin [m]."""
        if not (radius > 0 and length > 0):
            raise InvalidInputError(f"CollisionBody.cylinder {name!r}: radius and length must be > 0")
        return cls(
            name,
            frame,
            _T_or_eye(T_frame_body),
            coal.Cylinder(radius, length),
            "convex",
            surface_samples("cylinder", (radius, length), sample_spacing),
            "cylinder",
            (radius, length),
        )

    @classmethod
    def convex(
        cls,
        name: str,
        frame: str,
        points: ArrayLike,
        T_frame_body: ArrayLike | None = None,
        sample_spacing: float = 2e-2,
    ) -> CollisionBody:
        """The convex hull of ``points (N, 3)`` [m] (given in the body frame)."""
        from scipy.spatial import ConvexHull, QhullError

        P = as_array(points, "points", (3,)).reshape(-1, 3)
        try:
            hull = ConvexHull(P)
        except QhullError as exc:  # flat or degenerate point sets
            raise InvalidInputError(
                f"CollisionBody.convex {name!r}: points have no 3-D hull ({exc})"
            ) from None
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
        return cls(
            name,
            frame,
            _T_or_eye(T_frame_body),
            coal.Convex(pts, tris),
            "convex",
            _mesh_samples(V, F, sample_spacing),
            "convex",
            (),
            None,
            planes,
        )

    @classmethod
    def mesh(
        cls,
        name: str,
        frame: str,
        vertices: ArrayLike,
        faces: ArrayLike,
        T_frame_body: ArrayLike | None = None,
        chunk: int = 128,
    ) -> CollisionBody:
        """A closed triangle mesh ``vertices (V, 3)`` [m], ``faces (F, 3)`` (outward orientation is fixed by
        the sign of the enclosed volume), held as ``chunk``-triangle coal BVHs (see :class:`_MeshSolid`)."""
        V = as_array(vertices, "vertices", (3,)).reshape(-1, 3)
        F = np.asarray(faces, dtype=np.int64)
        if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0 or F.min() < 0 or F.max() >= len(V):
            raise InvalidInputError(
                f"CollisionBody.mesh {name!r}: faces must be (F, 3) vertex indices < {len(V)}"
            )
        vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0
        if vol < 0:
            F = F[:, ::-1].copy()
        solid = _MeshSolid(V, F, chunk)
        return cls(name, frame, _T_or_eye(T_frame_body), solid, "mesh", V.copy(), "mesh", (), solid)
