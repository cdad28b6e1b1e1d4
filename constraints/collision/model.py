"""The collision model: bodies placed with the cell's frames, the pairs to check, signed distances with
witness points and gradients over the 13 cell joints, and the check of a plan's waypoints.

This module does not load CasADi: :meth:`CollisionModel.clearance_function` imports the bridge
(:mod:`constraints.collision.casadi_bridge`) when called.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import coal
import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics.cell import N_JOINTS
from kinematics.errors import InvalidInputError
from kinematics.transforms import T_from_pose, as_array, euler_zyx_rate_matrix, rot_z, skew

from ..margin import Array, Margin
from .bodies import CollisionBody
from .mesh import _tf

if TYPE_CHECKING:  # pragma: no cover
    import casadi as ca

    from kinematics.cell import Cell

__all__ = ["Clearance", "ClearanceReport", "CollisionModel", "PairDistance"]

_LINK = {"link1": 0, "link2": 1, "link3": 2, "link4": 3, "link5": 4, "link6": 5, "flange": 6, "roller": 6}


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
                    raise InvalidInputError(
                        f"CollisionModel: unknown body {n!r} in pair {tuple(pr)}; bodies are {known}"
                    )
            a, b = (self.bodies[n] for n in pr)
            if a.kind == "mesh" and b.kind == "mesh":
                raise InvalidInputError(
                    f"CollisionModel: pair {tuple(pr)}: mesh-mesh distances are not supported"
                )
            if pr[0] == pr[1]:
                raise InvalidInputError(f"CollisionModel: pair {tuple(pr)} names one body twice")
            checked.append((str(pr[0]), str(pr[1])))
        self.pairs: tuple[tuple[str, str], ...] = tuple(checked)
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        self._req.gjk_tolerance = 1e-9  # tight: the gradients are taken at the witness points
        self._req.epa_tolerance = 1e-9
        self._frames_used = {b.frame for b in self.bodies.values()}

    # ------------------------------------------------------------------ construction
    @classmethod
    def default(
        cls,
        cell: Cell,
        mandrel: Any = None,
        pairs: Sequence[tuple[str, str]] | None = None,
        head_clearance: float = 0.03,
        sample_spacing: float = 2e-2,
    ) -> CollisionModel:
        """The default bodies (dimensions are assumptions) and pairs.

        Robot side: ``head`` (a 120 x 100 x 170 mm box in the roller frame whose front face is
        ``head_clearance`` behind the press point; the roller itself is not a body, it touches the mandrel
        by design), ``bracket`` (convex hull of the flange plate ±60 mm and the head's back face),
        ``flange`` (wrist housing: cylinder r = 70 mm, 100 mm long, behind the flange face),
        ``forearm`` (capsule along axis 4 over the middle of the forearm, r = 0.1·d4 + 5 mm). Platform side:
        ``top`` (plate: cylinder through the spherical joints + 20 mm, 20 mm thick, below F_t^P),
        ``spindle`` (rotary stage: cylinder r = 100 mm from the top to 40 mm below the mandrel frame),
        ``chuck`` (cylinder r = 80 mm, the last 40 mm below the mandrel frame, turning with φ) and
        ``mandrel`` (the mesh: a ``trimesh.Trimesh`` or ``(vertices, faces)`` in the mandrel frame;
        optional). Default pairs: every robot-side body against every platform-side body.
        """
        robot, plat = cell.robot, cell.platform
        p = robot.params
        # head: a block behind the press point in the roller frame (z into the mandrel); bracket: hull of the
        # flange plate and the block's back face
        hx, hy, hz = 0.12, 0.10, 0.17
        T_fr = cell.T_flange_roller
        T_head = T_fr @ T_from_pose([0, 0, -head_clearance - 0.5 * hz, 0, 0, 0])
        back = np.array(
            [[sx * hx / 2, sy * hy / 2, -head_clearance - hz, 1.0] for sx in (-1, 1) for sy in (-1, 1)]
        )
        back_f = (T_fr @ back.T).T[:, :3]
        plate = np.array([[sx * 0.06, sy * 0.06, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
        bodies = [
            CollisionBody.box("head", "flange", (hx, hy, hz), T_head, sample_spacing),
            CollisionBody.convex(
                "bracket", "flange", np.vstack([plate, back_f]), sample_spacing=sample_spacing
            ),
            CollisionBody.cylinder(
                "flange", "flange", 0.07, 0.10, T_from_pose([0, 0, -0.05, 0, 0, 0]), sample_spacing
            ),
        ]
        d4 = float(p.d[3])
        z0, z1 = -0.85 * d4, -0.25 * d4
        bodies.append(
            CollisionBody.capsule(
                "forearm",
                "link4",
                0.1 * d4 + 0.005,
                z1 - z0,
                T_from_pose([0, 0, 0.5 * (z0 + z1), 0, 0, 0]),
                sample_spacing,
            )
        )
        r_top = float(np.max(np.linalg.norm(plat.params.T[:, :2], axis=1))) + 0.02
        h = float(cell.T_top_mandrel[2, 3])
        bodies += [
            CollisionBody.cylinder(
                "top", "top", r_top, 0.02, T_from_pose([0, 0, -0.01, 0, 0, 0]), sample_spacing
            ),
            CollisionBody.cylinder(
                "spindle",
                "top",
                0.10,
                h - 0.04,
                T_from_pose([0, 0, 0.5 * (h - 0.04), 0, 0, 0]),
                sample_spacing,
            ),
            CollisionBody.cylinder(
                "chuck", "spindle", 0.08, 0.04, T_from_pose([0, 0, h - 0.02, 0, 0, 0]), sample_spacing
            ),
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
            F = cell.robot.frames(q)  # (7, 4, 4) in the robot base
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
    def _mesh_pair(
        self, mesh: CollisionBody, T_m: Array, conv: CollisionBody, T_c: Array
    ) -> tuple[float, Array, Array, Array]:
        """Signed distance mesh -> convex: ``(d, p_mesh, p_convex, n)`` (world) with
        ``d = n · (p_convex - p_mesh)`` and ``n`` the unit normal from the mesh to the convex body (outward
        at the mesh)."""
        solid = mesh._solid
        assert solid is not None
        R_m, t_m = T_m[:3, :3], T_m[:3, 3]
        T_mc = np.eye(4)
        T_mc[:3, :3] = R_m.T @ T_c[:3, :3]
        T_mc[:3, 3] = R_m.T @ (T_c[:3, 3] - t_m)  # the convex body in the mesh frame
        d, pm, pc, tri = solid.query_convex(conv, T_mc)
        n_out = solid.pseudo_normal(tri, pm)
        if d > 0.0 and n_out @ (pc - pm) >= 0.0:
            return d, R_m @ pm + t_m, R_m @ pc + t_m, R_m @ ((pc - pm) / d)
        # penetrating (crossing the surface or entirely inside): the deepest sample point of the convex body
        S = conv.samples @ T_mc[:3, :3].T + T_mc[:3, 3]
        depth, surf = solid.depths(S)
        k = int(np.argmax(depth))
        if depth[k] <= 0.0:  # crossing between the samples
            return min(d, 0.0), R_m @ pm + t_m, R_m @ pc + t_m, R_m @ n_out
        n = (surf[k] - S[k]) / depth[k]
        return -float(depth[k]), R_m @ surf[k] + t_m, R_m @ S[k] + t_m, R_m @ n

    def pair_distance(
        self,
        x: ArrayLike,
        pair: tuple[str, str] | int,
        gradient: bool = True,
        _st: dict[str, Any] | None = None,
    ) -> PairDistance:
        """Signed distance of one pair (by names or index in :attr:`pairs`) at ``x (13,)``."""
        x = _check_x(x)
        if isinstance(pair, (int, np.integer)):
            if not 0 <= int(pair) < len(self.pairs):
                raise InvalidInputError(f"pair index {pair} out of range 0..{len(self.pairs) - 1}")
            pair = self.pairs[int(pair)]
        names = tuple(pair)
        for nm in names:
            if nm not in self.bodies:
                raise InvalidInputError(f"unknown body {nm!r}; bodies are {', '.join(self.bodies)}")
        st = self._state(x) if _st is None else _st
        A, B = (self.bodies[nm] for nm in names)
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
            pa, pb, n = (
                np.array(res.getNearestPoint1()),
                np.array(res.getNearestPoint2()),
                np.array(res.normal),
            )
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
        grads = [o.gradient for o in out if o.gradient is not None]
        grad = np.stack(grads) if gradient and P else np.zeros((P, N_JOINTS))
        return Clearance(
            self.pairs,
            np.array([o.distance for o in out]),
            np.array([o.point_a for o in out]).reshape(P, 3),
            np.array([o.point_b for o in out]).reshape(P, 3),
            np.array([o.normal for o in out]).reshape(P, 3),
            grad,
        )

    def clearance_margins(self, x: ArrayLike, minimum: float = 0.01) -> Margin:
        """Rows ``clearance_<a>_<b>`` = signed distance - ``minimum`` [m] with gradients (the NLP/QP form)."""
        c = self.distances(x, gradient=True)
        return Margin(c.distance - minimum, c.gradient, tuple(f"clearance_{a}_{b}" for a, b in self.pairs))

    def check(self, X: ArrayLike, minimum: float = 0.0) -> ClearanceReport:
        """Signed distances of every pair at each waypoint ``X (M, 13)``; colliding where below ``minimum``
        [m]."""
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
        """CasADi ``Function`` ``x (13) -> clearance margins (P)`` [m] with an exact Jacobian (a Callback
        around :meth:`clearance_margins`; keep the returned object alive while it is used)."""
        from .casadi_bridge import ClearanceCallback

        return ClearanceCallback(name, self, float(minimum))


def _check_x(x: ArrayLike) -> Array:
    x = as_array(x, "x", (N_JOINTS,))
    if x.shape != (N_JOINTS,):
        raise InvalidInputError(f"x: expected the 13 cell joints, shape (13,), got {x.shape}")
    return x
