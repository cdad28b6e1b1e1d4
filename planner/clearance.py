"""The job's clearance: its collision model and the check of a decomposition against it.

With ``[decomposition] clearance`` set, one :class:`constraints.collision.CollisionModel` is built per job
(:func:`clearance_model`: the default bodies, the job's mandrel as a closed solid when it is one
(:meth:`planner.mandrels.Mandrel.to_solid`), the job's pairs). The NLP keeps the clearance at every waypoint;
every plan, whichever the method, is re-checked with :meth:`CollisionModel.check` (:func:`check_clearance`,
:class:`ClearanceCheck`, in ``plan.meta["clearance"]`` and merged into ``plan.check``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .check import PlanCheck, Violation, ViolationKind

if TYPE_CHECKING:  # pragma: no cover
    from constraints.collision import CollisionModel
    from kinematics.cell import Cell

    from .decompose import Decomposition
    from .jobs import Job
    from .mandrels import Mandrel

__all__ = ["ClearanceCheck", "check_clearance", "clearance_model"]


@dataclass(frozen=True)
class ClearanceCheck:
    """A decomposition checked against the job's clearance by the collision model (not the NLP's rows).

    Attributes:
        minimum: the job's clearance [m].
        pairs: the checked pairs ``(robot-side body, platform-side body)``.
        pair_min: ``(P,)`` [m] the least signed distance of each pair over the course.
        min_distance: [m] the least of all; ``pair``/``waypoint``: where it is.
        colliding: the waypoints where some pair is closer than ``minimum`` (less the NLP's tolerance
            :data:`planner.decompose.nlp.CLEARANCE_TOL`).
    """

    minimum: float
    pairs: tuple[tuple[str, str], ...]
    pair_min: tuple[float, ...]
    min_distance: float
    pair: tuple[str, str]
    waypoint: int
    colliding: tuple[int, ...]

    @property
    def ok(self) -> bool:
        """True when no waypoint is below the clearance."""
        return not self.colliding

    def message(self) -> str:
        """``""`` when :attr:`ok`, else the worst pair, its waypoint and distance [mm], and the colliding
        count."""
        if self.ok:
            return ""
        n = len(self.colliding)
        return (
            f"clearance {self.pair[0]}–{self.pair[1]} at waypoint {self.waypoint} is "
            f"{self.min_distance * 1e3:.1f} mm < {self.minimum * 1e3:.1f} mm ({n} waypoint{'s' * (n != 1)} "
            f"below, first {self.colliding[0]})"
        )

    def to_check(self) -> PlanCheck:
        """The clearance verdict as a :class:`PlanCheck` (one violation for the worst pair, with the
        count)."""
        least = {"clearance_mm": self.min_distance * 1e3}
        if self.ok:
            return PlanCheck(least=least)
        v = Violation(
            ViolationKind.CLEARANCE,
            f"{self.pair[0]}/{self.pair[1]}",
            waypoint=self.waypoint,
            value=self.min_distance * 1e3,
            detail=self.message(),
        )
        return PlanCheck((v,), len(self.colliding), least)

    def to_meta(self) -> dict[str, Any]:
        """JSON-ready: the plan metadata's ``clearance`` entry (SI)."""
        return {
            "minimum_m": self.minimum,
            "min_distance_m": self.min_distance,
            "pair": list(self.pair),
            "waypoint": self.waypoint,
            "ok": self.ok,
            "message": self.message(),
            "colliding_waypoints": list(self.colliding[:200]),
            "n_colliding": len(self.colliding),
            "pairs": {f"{a}-{b}": v for (a, b), v in zip(self.pairs, self.pair_min)},
        }


def check_clearance(model: CollisionModel, d: Decomposition, minimum: float) -> ClearanceCheck:
    """Check every waypoint of ``d`` against ``minimum`` [m] with ``model`` (:meth:`CollisionModel.check`)."""
    from .decompose.nlp import CLEARANCE_TOL

    rep = model.check(d.joints, minimum - CLEARANCE_TOL)
    i = int(np.argmin(rep.min_distance))
    return ClearanceCheck(
        float(minimum),
        tuple(rep.pairs),
        tuple(float(v) for v in rep.distance.min(axis=0)),
        float(rep.min_distance[i]),
        rep.pairs[int(rep.worst_pair[i])],
        i,
        tuple(int(k) for k in np.nonzero(rep.colliding)[0]),
    )


def clearance_model(
    job: Job, cell: Cell, mandrel: Mandrel | None = None, T_mandrel_geometry: np.ndarray | None = None
) -> CollisionModel | None:
    """The job's collision model, or ``None`` when ``[decomposition] clearance`` is unset.

    :meth:`CollisionModel.default` bodies, the job's mandrel (``mandrel``, default
    :func:`~planner.jobs.build.build_mandrel`; placed by ``T_mandrel_geometry``, default
    :func:`~planner.jobs.build.placement_T`) as a closed solid (:meth:`Mandrel.to_solid`) when it is one, and
    the job's ``clearance_pairs`` (default: the forearm against every platform-side body of the model: the
    pairs the decomposition can change). Raises
    :class:`JobFileError` (``decomposition.clearance_pairs``) when a pair names the mandrel and it is no
    closed solid.
    """
    dec = job.spec.decomposition
    if dec.clearance is None:
        return None
    from constraints.collision import CollisionModel

    from .jobs.build import build_mandrel, placement_T

    mandrel = build_mandrel(job) if mandrel is None else mandrel
    solid = mandrel.to_solid(placement_T(job) if T_mandrel_geometry is None else T_mandrel_geometry)
    if dec.clearance_pairs is None:
        pairs = [
            ("forearm", b) for b in ("top", "spindle", "chuck") + (("mandrel",) if solid is not None else ())
        ]
    else:
        pairs = [(str(a), str(b)) for a, b in dec.clearance_pairs]
        if solid is None and any(b == "mandrel" for _, b in pairs):
            raise job.error_at(
                "decomposition.clearance_pairs",
                f"the {mandrel.kind} mandrel is not a closed solid (its mesh cannot be closed by "
                f"capping its open ends), so no distance to it can be checked; drop the pairs "
                f"with 'mandrel'",
            )
    return CollisionModel.default(cell, mandrel=solid, pairs=pairs)
