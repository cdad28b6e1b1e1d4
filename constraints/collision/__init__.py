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


**Modules.** :mod:`.bodies` (the bodies and their frames), :mod:`.mesh` (the mesh signed distance and surface
sampling), :mod:`.model` (the model, its distances and checks) and :mod:`.casadi_bridge` (the CasADi callbacks
of :meth:`CollisionModel.clearance_function`). Importing the geometry does not load CasADi: only the bridge
does, when a clearance function is made.
"""

from __future__ import annotations

from .bodies import FRAMES, CollisionBody
from .mesh import surface_samples
from .model import Clearance, ClearanceReport, CollisionModel, PairDistance

__all__ = [
    "FRAMES",
    "Clearance",
    "ClearanceReport",
    "CollisionBody",
    "CollisionModel",
    "PairDistance",
    "surface_samples",
]
