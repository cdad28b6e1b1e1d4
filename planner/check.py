"""The typed verdict of a plan: is it what a real cell can run, and if not, where and by how much.

A :class:`PlanCheck` is taken on what is actually written — the plan's 8 ms samples (and the waypoints the
decomposition reports) — and travels with the :class:`~planner.plan.Plan`. ``Plan.meta["check"]`` is its
JSON view, written at save time; nothing downstream reads verdicts from dict keys.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["ViolationKind", "Violation", "PlanCheck", "MAX_LISTED"]

MAX_LISTED = 50  # violations kept per check (the count is kept whole)


class ViolationKind(enum.StrEnum):
    """What a violation breaks. Every kind makes the plan infeasible."""

    OUT_OF_REACH = "out_of_reach"          # no IK for the roller pose
    OUTSIDE_LIMITS = "outside_limits"      # a joint position outside its range
    WRIST_ZONE = "wrist_zone"              # |J5| inside the controller's wrist stop zone
    CRANK_RANGE = "crank_range"            # a platform crank outside its actuator range
    TANGENCY = "tangency"                  # a platform leg at (or past) its tangency margin
    VELOCITY = "velocity"                  # a joint's finite-difference velocity over its limit
    ACCELERATION = "acceleration"          # ... acceleration over its limit
    JERK = "jerk"                          # ... jerk over its limit (devices with a jerk limit)
    LAYUP_SPEED = "layup_speed"            # the roller faster than the lay-up speed along the course
    CLEARANCE = "clearance"                # two bodies closer than the job's clearance
    GRID = "grid"                          # the sample grid itself (non-uniform, not ending at rest)


@dataclass(frozen=True)
class Violation:
    """One place where a plan leaves what the cell can run.

    Attributes:
        kind: what is broken.
        joint: the joint or body concerned (``"J5"``, ``"crank3"``, ``"spindle"``, ``"forearm/mandrel"``) or
            ``None``.
        sample: index into ``plan.t`` of the (first) offending sample, or ``None`` when only a waypoint is
            known (then ``waypoint`` is set).
        time: [s] plan time of ``sample`` (``None`` with it).
        value: the offending quantity there, in the joint's own edge unit (deg for serial joints and their
            rates, rad for cranks, mm for clearances), or ``None``.
        ratio: value / limit for rates (> 1 is over), or ``None``.
        waypoint: index of the course waypoint, where the violation was found on waypoints.
        detail: a short human sentence.
    """

    kind: ViolationKind
    joint: str | None = None
    sample: int | None = None
    time: float | None = None
    value: float | None = None
    ratio: float | None = None
    waypoint: int | None = None
    detail: str = ""

    def describe(self) -> str:
        """One line naming kind, joint, where and how far."""
        where = []
        if self.sample is not None:
            where.append(
                f"sample {self.sample}" + (f" (t = {self.time:.3f} s)" if self.time is not None else "")
            )
        if self.waypoint is not None:
            where.append(f"waypoint {self.waypoint}")
        s = f"{self.kind.value}"
        if self.joint:
            s += f" {self.joint}"
        if where:
            s += " at " + ", ".join(where)
        if self.value is not None:
            s += f" = {self.value:.4g}"
        if self.ratio is not None:
            s += f" ({self.ratio:.3g}× its limit)"
        if self.detail:
            s += f": {self.detail}"
        return s

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind.value,
            "joint": self.joint,
            "sample": self.sample,
            "time": self.time,
            "value": self.value,
            "ratio": self.ratio,
            "waypoint": self.waypoint,
            "detail": self.detail,
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Violation:
        return cls(
            kind=ViolationKind(d["kind"]),
            joint=d.get("joint"),
            sample=d.get("sample"),
            time=d.get("time"),
            value=d.get("value"),
            ratio=d.get("ratio"),
            waypoint=d.get("waypoint"),
            detail=d.get("detail", ""),
        )


@dataclass(frozen=True)
class PlanCheck:
    """The verdict on a plan's samples.

    Attributes:
        violations: the first :data:`MAX_LISTED` violations, in sample (then waypoint) order.
        n_violations: how many there were in all.
        least: the least margin (or the largest ratio, for ``*_ratio`` keys) of each checked quantity over
            the whole plan, e.g.
            ``{"velocity_ratio": 0.93, "acceleration_ratio": 0.99, "min_abs_j5_deg": 6.1}``.
    """

    violations: tuple[Violation, ...] = ()
    n_violations: int = 0
    least: Mapping[str, float] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        """True when nothing is violated."""
        return self.n_violations == 0

    @property
    def first(self) -> Violation | None:
        """The first violation, or ``None``."""
        return self.violations[0] if self.violations else None

    def summary(self) -> str:
        """``"ok"`` or the count and the first violation, in one line."""
        if self.feasible:
            return "ok"
        assert self.first is not None
        return (
            f"{self.n_violations} violation{'s' if self.n_violations > 1 else ''}; "
            f"first: {self.first.describe()}"
        )

    @classmethod
    def of(cls, violations: Iterable[Violation], least: Mapping[str, float] | None = None) -> PlanCheck:
        """A check from all violations found (kept in order, the first :data:`MAX_LISTED` listed)."""
        v = list(violations)
        v.sort(
            key=lambda x: (
                x.sample if x.sample is not None else -1,
                x.waypoint if x.waypoint is not None else -1,
            )
        )
        return cls(tuple(v[:MAX_LISTED]), len(v), dict(least or {}))

    def merged(self, other: PlanCheck) -> PlanCheck:
        """This check and ``other`` (e.g. the clearance check) as one."""
        v = sorted(
            self.violations + other.violations,
            key=lambda x: (
                x.sample if x.sample is not None else -1,
                x.waypoint if x.waypoint is not None else -1,
            ),
        )
        return PlanCheck(
            tuple(v[:MAX_LISTED]), self.n_violations + other.n_violations, {**self.least, **other.least}
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "feasible": self.feasible,
            "n_violations": self.n_violations,
            "violations": [v.to_json() for v in self.violations],
            "least": {k: float(x) for k, x in self.least.items()},
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> PlanCheck:
        return cls(
            tuple(Violation.from_json(v) for v in d.get("violations", [])),
            int(d.get("n_violations", 0)),
            dict(d.get("least", {})),
        )
