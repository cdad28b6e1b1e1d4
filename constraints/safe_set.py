"""One safe set, offline and online: what a safe configuration is (:func:`joint_issues`, with its
:class:`IssueKind` and :class:`ThresholdOptions`), and the margins the NLP plans with, the online QP keeps
softly and the safety supervisor enforces hard (SI: rad, m; tangency dimensionless, ``sqrt(D_i) / L_i``).

Every number is read from the cell's data file, the ``[default.safe_set]`` table of
``kinematics/data/cells.toml`` (with its sources); this module is the one place code takes them from.

Three nested tiers, each at least as tight as the next, so that a plan the NLP made never starts the online
QP infeasible and the QP's soft margins are met before the supervisor has to hold:

=============  ===================  ===================  ======================  =======================
quantity       ``PLAN`` (NLP)       ``POLICY`` (QP)      ``SUPERVISOR`` (hard)   source
=============  ===================  ===================  ======================  =======================
joint margin   0.2 deg              0.1 deg              0.02 deg                0.2 deg: thesis §7.3.1
                                                                                 trigger; others assumed
wrist |J5| >=  4.0 deg              3.8 deg              3.6 deg                 4.0 trigger / 3.5 stop:
                                                                                 thesis §7.3.2; rest assumed
crank margin   0.02 rad             0.012 rad            0.004 rad               inside ±0.9948 rad
                                                                                 (thesis §4.3.1); assumed
leg tangency   0.05                 0.04                 0.02                    assumed (see
                                                                                 constraints.platform_singularity)
elbow factor   0.02 m (NLP, factor) 2 deg (QP, angle)    --                      assumed
shoulder       0.05 m               0.05 m               --                      assumed
=============  ===================  ===================  ======================  =======================

The NLP's solution meets its rows to IPOPT's tolerance (1e-5 and a node grid tightening of 1e-3), so a plan
may sit a little inside the ``PLAN`` margins (0.0197 rad from the crank limit was measured on the demo's
second course); the gap to ``POLICY`` (0.008 rad) absorbs that.

Rates are physical, not margins: the supervisor bounds the per-cycle change of every commanded joint by its
speed limit (serial: :attr:`kinematics.params.JointLimits.velocity`, the datasheet's, an assumption recorded
there; cranks: the platform's ``velocity``) times the cycle, scaled by :attr:`SafeSet.rate_fraction`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from kinematics.params import safe_set_data

if TYPE_CHECKING:
    from kinematics.cell import Cell

__all__ = [
    "LIMIT_TRIGGER",
    "PLAN",
    "POLICY",
    "SUPERVISOR",
    "WRIST_STOP",
    "WRIST_TRIGGER",
    "IssueKind",
    "SafeSet",
    "ThresholdOptions",
    "WaypointIssue",
    "check_nested",
    "joint_issues",
]

_DATA = safe_set_data("default")

WRIST_STOP: float = _DATA["wrist_stop"]
"""The Fanuc stops for |J5| <= 3.5 deg (thesis §7.3.2) [rad]."""
WRIST_TRIGGER: float = _DATA["wrist_trigger"]
"""The thesis's wrist trigger |J5| <= 4.0 deg (§7.3.2) [rad]."""
LIMIT_TRIGGER: float = _DATA["limit_trigger"]
"""The thesis's joint-limit trigger 0.2 deg before the limit (§7.3.1) [rad]."""


@dataclass(frozen=True)
class SafeSet:
    """One tier of margins (see the module docstring).

    Attributes:
        joint_margin: every serial controller joint this far inside its limits [rad].
        wrist_margin: |J5| (controller) at least this [rad].
        crank_margin: every crank this far inside ±theta_limit [rad].
        min_tangency: every leg's ``sqrt(D_i) / L_i`` at least this (dimensionless).
        elbow_margin: elbow margin in the tier's own unit (NLP: factor [m]; QP: elbow angle [rad]).
        shoulder_margin: the wrist centre at least this far from axis 1 [m].
        rate_fraction: fraction of the speed limits one cycle may use (1.0: the limit itself).
    """

    joint_margin: float
    wrist_margin: float
    crank_margin: float
    min_tangency: float
    elbow_margin: float = 0.0
    shoulder_margin: float = 0.0
    rate_fraction: float = 1.0


PLAN = SafeSet(joint_margin=LIMIT_TRIGGER, wrist_margin=WRIST_TRIGGER, **_DATA["plan"])
"""The offline NLP's margins (:class:`planner.decompose.nlp.NlpOptions` defaults read them): the thesis's
triggers for the joints and the wrist."""

POLICY = SafeSet(**_DATA["policy"])
"""The online QP's soft margins (assumptions between the plan's and the supervisor's)."""

SUPERVISOR = SafeSet(**_DATA["supervisor"])
"""What the safety supervisor enforces on every command that leaves the corrector (assumptions, strictly
inside the Fanuc's stops and the platform's range)."""


def check_nested(outer: SafeSet = PLAN, middle: SafeSet = POLICY, inner: SafeSet = SUPERVISOR) -> None:
    """Raise ``ValueError`` naming the field if the tiers are not nested (outer >= middle >= inner)."""
    for name in ("joint_margin", "wrist_margin", "crank_margin", "min_tangency"):
        a, b, c = getattr(outer, name), getattr(middle, name), getattr(inner, name)
        if not a >= b >= c:
            raise ValueError(f"safe set: {name} not nested (plan {a} >= policy {b} >= supervisor {c})")
    if inner.wrist_margin <= WRIST_STOP:
        raise ValueError(
            f"safe set: supervisor wrist_margin {inner.wrist_margin} must exceed the stop {WRIST_STOP}"
        )


class IssueKind(enum.StrEnum):
    """Why a waypoint leaves the safe set. :attr:`blocking` is the one rule of what makes a plan
    infeasible (:attr:`planner.decompose.Decomposition.feasible`)."""

    OUT_OF_REACH = "out_of_reach"  # no IK for the roller pose
    OUTSIDE_LIMITS = "outside_limits"  # a serial joint outside its range
    NEAR_LIMIT = "near_limit"  # inside the range, within the limit trigger of it (a warning)
    WRIST_ZONE = "wrist_zone"  # |J5| inside the controller's wrist stop zone
    CRANK_RANGE = "crank_range"  # a platform crank outside its actuator range

    @property
    def blocking(self) -> bool:
        """True when a real cell cannot run the waypoint (every kind but :attr:`NEAR_LIMIT`)."""
        return self is not IssueKind.NEAR_LIMIT


class WaypointIssue(NamedTuple):
    """A place where a decomposition leaves the machines' safe set.

    ``kind``: an :class:`IssueKind`. ``joint``: the joint's name (``"J5"``, ``"crank3"``…) or ``None``;
    ``value``: the joint's value there [deg for serial joints, rad for cranks].
    """

    index: int  # type: ignore[assignment]  # the waypoint's index (shadows tuple.index, as it always has)
    kind: IssueKind
    joint: str | None
    value: float | None


@dataclass(frozen=True)
class ThresholdOptions:
    """Zones of §7.3 [rad]: the Fanuc stops for |J5| ≤ ``wrist_stop``; triggers sit ``limit_trigger`` before
    a joint limit and at |J5| ≤ ``wrist_trigger``."""

    wrist_stop: float = WRIST_STOP
    wrist_trigger: float = WRIST_TRIGGER
    limit_trigger: float = LIMIT_TRIGGER


def joint_issues(
    q: np.ndarray, theta: np.ndarray, cell: Cell, *, thresholds: ThresholdOptions = ThresholdOptions()
) -> list[WaypointIssue]:
    """Issues of DH joint vectors ``q (M, 6)`` [rad] and cranks ``theta (M, 6)`` [rad] (limits, triggers,
    wrist zone, crank range), sorted by waypoint."""
    robot = cell.robot
    J = robot.controller_from_dh(q)
    lo, hi = robot.limits.lower, robot.limits.upper
    out: list[WaypointIssue] = []
    beyond = (J < lo) | (J > hi)
    near = ~beyond & ((J < lo + thresholds.limit_trigger) | (J > hi - thresholds.limit_trigger))
    for i, j in zip(*np.nonzero(beyond)):
        out.append(WaypointIssue(int(i), IssueKind.OUTSIDE_LIMITS, f"J{j + 1}", float(np.rad2deg(J[i, j]))))
    for i, j in zip(*np.nonzero(near)):
        out.append(WaypointIssue(int(i), IssueKind.NEAR_LIMIT, f"J{j + 1}", float(np.rad2deg(J[i, j]))))
    for i in np.nonzero(np.abs(J[:, 4]) <= thresholds.wrist_stop)[0]:
        out.append(WaypointIssue(int(i), IssueKind.WRIST_ZONE, "J5", float(np.rad2deg(J[i, 4]))))
    lim = cell.platform.params.theta_limit
    for i, j in zip(*np.nonzero(np.abs(theta) > lim)):
        out.append(WaypointIssue(int(i), IssueKind.CRANK_RANGE, f"crank{j + 1}", float(theta[i, j])))
    return sorted(out)
