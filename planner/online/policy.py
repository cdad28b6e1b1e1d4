"""The policy interface of the online corrector and its value objects (thesis §6.2, Fig. 6.1).

Every cycle (8 ms) the cell controller hands the corrector a :class:`Measurement`; the corrector builds a
:class:`CellState` (encoders + platform pose estimate + the plan's sample) and asks its :class:`Policy` for
the platform's target *offset relative to the plan* (:class:`PolicyOutput`): a relative transform ``dT``
(as a pose vector) composed on the plan's platform pose of the sample the command is for,
``T(pose_cmd) = T(plan.pose[k + 1]) · T(offset)`` — zero reproduces the plan. The corrector then shapes the
platform move (:mod:`planner.online.moves`), turns the platform motion into the serial robot's path correction
(:mod:`planner.online.compensation`) and returns a :class:`Command`.

Conventions (:mod:`kinematics.cell`): ``q`` serial DH joints [rad]; platform ``pose`` = (x, y, z [m],
alpha, beta, gamma [rad]) of F_t^P in the platform base; ``phi`` spindle angle [rad].
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell
    from kinematics.tracking import Measurement as SensorFrame
    from planner.plan import Plan

Array = np.ndarray

__all__ = ["CellState", "Command", "Measurement", "PlanData", "Policy", "PolicyOutput", "Status"]


class Status(enum.IntEnum):
    """Outcome of one corrector step."""

    OK = 0
    """The policy's command was used."""
    FALLBACK = 1
    """The policy failed this cycle (QP infeasible / not solved in budget); its fallback was used."""
    HOLD = 2
    """The safety supervisor rejected the candidate command (``info["reason"]`` names the failed check); the
    last safe pair (platform, flange target) — or the last safe platform pose alone — is held."""
    BAD_INPUT = 3
    """The measurement was unusable or implausible (NaN, wrong shape, ``None``, a time that is not the next
    cycle's, encoder or spindle reads that jump beyond what the machines can move in the elapsed cycles); the
    last safe command is repeated and ``info["reason"]`` says why."""
    FINISHED = 4
    """The plan is over; the last sample is held."""


@dataclass(frozen=True)
class Measurement:
    """What the cell controller reads in one cycle.

    Attributes:
        t: cycle time [s] from the plan's start.
        q: ``(6,)`` serial encoders, DH joint variables [rad].
        phi: spindle encoder [rad].
        theta: ``(6,)`` platform crank encoders [rad], or ``None``.
        frame: the platform tool frame F_t^P's pose delivered by the photogrammetry sensor this cycle
            (:class:`kinematics.tracking.Measurement`, ``T`` = ``T_world_top``, stamped at capture), or
            ``None`` when no frame arrived (between frames, dropout, fewer than 4 targets).
        serial_frame: the serial tool frame F_t^S (the roller) seen by the same sensor in the same frame
            (thesis §6.6, Eq. 6-40/6-41; ``T`` = ``T_world_roller``, stamped at capture), or ``None`` (not
            seen, or a sensor that tracks the platform only): the corrector learns the serial robot's tool
            error from it and corrects the flange target.
    """

    t: float
    q: Array
    phi: float
    theta: Array | None = None
    frame: SensorFrame | None = None
    serial_frame: SensorFrame | None = None


@dataclass(frozen=True, eq=False)
class PlanData:
    """Per-sample quantities of a plan, computed once when a corrector is built (all ``(N, ...)``).

    Attributes:
        plan: the plan.
        J: ``(N, 6)`` serial joints in the controller convention [rad].
        T_world_mandrel: ``(N, 4, 4)`` planned mandrel frame in the world.
        T_world_roller: ``(N, 4, 4)`` planned roller pose in the world.
        T_robot_flange: ``(N, 4, 4)`` planned flange pose in the robot base.
        T_platform_top: ``(N, 4, 4)`` ``T(plan.pose[k])``, the planned F_t^P in the platform base, computed by
            the corrector's scalar :func:`planner.online.scalar.T_from_pose_into` (the very values the
            per-cycle code would compute from the pose vector; ``None`` if built without it).
        T_world_top: ``(N, 4, 4)`` ``T_world_platform @ T_platform_top[k]`` (one 4x4 product each, as the
            corrector computes it per cycle; ``None`` if built without it).
    """

    plan: Plan
    J: Array
    T_world_mandrel: Array
    T_world_roller: Array
    T_robot_flange: Array
    T_platform_top: Array | None = None
    T_world_top: Array | None = None

    @classmethod
    def build(cls, cell: Cell, plan: Plan) -> PlanData:
        """Precompute the plan's frames for ``cell`` (vectorised, except the two per-cycle twins above, built
        sample by sample with the per-cycle functions so that they are bitwise what a cycle computes)."""
        from kinematics.transforms import inv_T

        from .scalar import T_from_pose_into

        T_wm = cell.T_world_mandrel(plan.pose, plan.phi)
        T_wr = T_wm @ plan.T_mandrel_roller
        T_rf = inv_T(cell.T_world_robot) @ T_wr @ inv_T(cell.T_flange_roller)
        T_wp = np.asarray(cell.T_world_platform, float)
        T_top = np.empty((plan.n, 4, 4))
        T_wt = np.empty((plan.n, 4, 4))
        pose = np.asarray(plan.pose, float)
        for k in range(plan.n):
            T_from_pose_into(pose[k], T_top[k])
            np.matmul(T_wp, T_top[k], out=T_wt[k])
        return cls(plan, cell.robot.controller_from_dh(plan.q), T_wm, T_wr, T_rf, T_top, T_wt)

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.plan.n


@dataclass
class CellState:
    """The corrector's view of the cell in one cycle (one instance, updated in place: no allocation).

    Attributes:
        t: time [s]; k: the plan sample of this cycle; k_next: the sample the command is for (k + 1,
            clamped).
        q: ``(6,)`` serial DH joints (encoders) [rad]; J: ``(6,)`` the same in the controller convention.
        J_prev: ``(6,)`` controller joints of the previous cycle (for direction indicators, Eq. 6-20).
        phi: spindle encoder [rad].
        pose: ``(6,)`` estimated platform pose now [m, rad] (= ``pose_cmd`` for policies that do not use the
            estimate); T_world_top: ``(4, 4)`` the same frame.
        theta: ``(6,)`` crank angles (encoders, or the IK of ``pose``) [rad].
        pose_cmd: ``(6,)`` platform pose commanded in the previous cycle (the set-point for sample ``k``).
        offset_cmd: ``(6,)`` that command's offset relative to the plan's pose of sample ``k``
            (``T(pose_cmd) = T(plan.pose[k]) T(offset_cmd)``).
        theta_cmd: ``(6,)`` the cranks of ``pose_cmd`` [rad] (the supervisor's, exact).
        plan: the :class:`PlanData`.
    """

    plan: PlanData
    t: float = 0.0
    k: int = 0
    k_next: int = 0
    q: Array = field(default_factory=lambda: np.zeros(6))
    J: Array = field(default_factory=lambda: np.zeros(6))
    J_prev: Array = field(default_factory=lambda: np.zeros(6))
    phi: float = 0.0
    pose: Array = field(default_factory=lambda: np.zeros(6))
    T_world_top: Array = field(default_factory=lambda: np.eye(4))
    theta: Array = field(default_factory=lambda: np.zeros(6))
    pose_cmd: Array = field(default_factory=lambda: np.zeros(6))
    offset_cmd: Array = field(default_factory=lambda: np.zeros(6))
    theta_cmd: Array = field(default_factory=lambda: np.zeros(6))


class PolicyOutput(NamedTuple):
    """A policy's answer for one cycle (a NamedTuple: cheap to build every cycle).

    Attributes:
        target: ``(6,)`` the platform's target offset relative to the plan (a pose vector of ``dT``, in the
            plan's F_t^P, [m, rad]; shaped by the mover before it is commanded; zeros = the plan).
        target_velocity: ``(6,)`` the rate the offset moves at [m/s, rad/s] (zeros for a point-to-point
            move).
        trigger: the active avoidance (``""``, ``"wrist"``, ``"elbow"``, ``"shoulder"``, ``"joint5"``, ...).
        ok: False if the policy failed this cycle (the corrector then uses the fallback).
        info: solver statistics (QP: status, iterations, run time [s]; iterations 0: the equality-constrained
            optimum held every row and OSQP was not called, :meth:`planner.online.qp.QpProblem.interior`).
        target_acceleration: ``(6,)`` the target's acceleration, or ``None`` (tracking policies).
    """

    target: Array
    target_velocity: Array
    trigger: str = ""
    ok: bool = True
    info: dict[str, Any] | None = None
    target_acceleration: Array | None = None


class Command(NamedTuple):
    """The corrector's output for one cycle (a NamedTuple: cheap to build every cycle).

    Timing: the command returned by the step of cycle ``k`` (measurement time ``t = k dt``) is the set-point
    for plan sample ``k + 1``: the platform pose and the flange target to be reached at ``t + dt``. A plant
    that reaches each set-point one cycle later reproduces the plan exactly (with ``NoCorrection``) or keeps
    the roller on its planned pose relative to the mandrel (the correcting policies).

    Attributes:
        t: time of the measurement [s]; k: plan sample the command is for.
        platform_pose: ``(6,)`` platform pose to command now [m, rad] (inside the crank range).
        platform_theta: ``(6,)`` its crank angles [rad].
        T_robot_flange: ``(4, 4)`` the serial robot's corrected flange target in its base [m].
        correction: ``(6,)`` the path correction relative to the plan's flange pose, ``[dp; dw]`` in the
            robot base (:func:`kinematics.transforms.pose_error` of plan -> target) [m, rad] — what the
            Fanuc's DPM adds.
        status: :class:`Status`.
        trigger: the policy's active avoidance.
        info: solver statistics or ``None``; on ``HOLD`` / ``BAD_INPUT`` ``{"reason": check or input}``.
    """

    t: float
    k: int
    platform_pose: Array
    platform_theta: Array
    T_robot_flange: Array
    correction: Array
    status: Status
    trigger: str = ""
    info: dict[str, Any] | None = None


@runtime_checkable
class Policy(Protocol):
    """An offset policy (thesis Fig. 6.12): measured state -> platform target.

    ``bind`` is called once by the corrector (all set-up work goes there); ``reset`` before a run;
    ``decide`` every cycle (no set-up work, no large allocation).

    Optional: ``repeats_outputs = True`` tells the corrector that a :class:`PolicyOutput` object returned
    again (``is`` the previous cycle's) holds the same values: it then reuses its checks of that output.
    """

    name: str
    compensate: bool
    """False: the serial robot follows the plan as it is (no compensation pose)."""
    tracking: bool
    """True: the target moves every cycle (ruckig tracks it); False: point-to-point moves."""
    uses_estimate: bool
    """True: the policy reads ``CellState.pose`` (the platform pose estimate) every cycle; False: the
    corrector leaves it equal to ``pose_cmd`` (the command it sent) and saves the estimate's cost."""

    def bind(self, cell: Cell, data: PlanData, dt: float) -> None: ...

    def reset(self, state: CellState) -> None: ...

    def decide(self, state: CellState) -> PolicyOutput: ...
