"""The thesis's offset generator (§6.5, Fig. 6.12, Eq. 6-13 … 6-39) as a :class:`Policy`.

Triggers are tested on the encoders (controller convention, as the thesis's Fanuc reports them):

- joint limits (Eq. 6-36): ``J_i >= upper_i - thr`` or ``J_i <= lower_i + thr`` -> rotate the platform about
  the z axis of joint i by ``Delta_i`` (Eq. 6-37), away from the limit (Eq. 6-38);
- wrist (Eq. 6-13): ``|J5| <= thr_5`` -> rotate the platform about the z axis of joint 5 (Eq. 6-22, the
  orientation part only: the platform turns about its own origin) by ``Delta = -+Delta_5`` chosen by the
  direction indicator ``d = J5(k) - J5(k-1)`` (Eq. 6-20/6-23): ``d > 0`` (coming from the negative side)
  -> ``Delta = -Delta_5``;
- elbow (Eq. 6-25): the elbow index within ``thr_3`` of its singular value -> translate the platform by
  ``Delta_d3`` along the y axis of frame 3 (Eq. 6-30); the index is the one derived from the Jacobian
  (DESIGN.md errata): the exact elbow angle of :func:`constraints.singularity.elbow_trigger`
  (``mode="exact"``), ``q3 + atan2(d4, a3)`` folded, kept in [rad] — the elbow factor [m] is
  ``hypot(a3, d4) · sin(index)`` (so ``thr_3 = 3 deg`` is ``|elbow| <= 45.6 mm`` on the M-20iA);
- shoulder (Eq. 6-32): the wrist centre within ``d_min`` of joint 1's axis in both x and y -> translate the
  platform by ``Delta_d`` along the base x axis (Eq. 6-34): :func:`constraints.singularity.shoulder_trigger`
  (``mode="thesis"``) [m].

The measures are the :mod:`constraints.singularity` ones; the per-cycle elbow test uses their scalar twin
:class:`planner.online.scalar.ArmFactors` (tested equal), the J5 test reads the encoders (the value of
:func:`constraints.singularity.wrist_trigger`).

Angles ``Delta`` are changes of the *controller* joint (the thesis's convention); the platform rotation
about the DH axis z_i is ``Delta / M_ii`` (``J = M q + c``). For translations the thesis does not say which
way is "away"; the direction is the one whose predicted index (the IK of the compensated target) improves.

One offset at a time: it is computed once when the trigger fires (from the encoders and the platform pose last
commanded — the thesis reads the latter from the sensor; the command is where the platform is going) as a
relative transform ``dT`` of the plan's platform pose (the equations are relative: Eq. 6-22/6-30/6-34/6-37),
moved in with a jerk-limited move and held — composed on the plan's pose every cycle, so the plan's own
platform motion goes on under the offset; when the trigger clears, "return" drives ``dT`` to the identity.
The wrist offset's direction is ``sign(J5)`` (push J5 away from zero on the side it is on); the thesis's
direction indicator ``J5(k) - J5(k-1)`` (Eq. 6-20/6-23) gives the same direction on an approach but pushes
J5 *through* zero when the trigger fires on a receding J5. **Release (Eq. 6-24, 6-31, 6-35, 6-39) is tested
on the offline plan's value at
the current sample** — what the joint would be without the offset. The thesis does not say on which value;
on the measured joint the release would fire at once (the offset itself moved the joint out of the
trigger band) and the platform would chatter in and out. The shoulder release is the complement of its
trigger (the printed Eq. 6-35 "both > d_min" would never release on the x axis).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from constraints.safe_set import LIMIT_TRIGGER, WRIST_TRIGGER
from kinematics.transforms import T_from_pose, euler_zyx_from_matrix, inv_T, so3_exp

from .policy import CellState, PlanData, PolicyOutput
from .scalar import ArmFactors

if TYPE_CHECKING:
    from kinematics.cell import Cell
    from kinematics.serial import SerialRobot

Array = np.ndarray

__all__ = ["PlanTriggers", "RuleBasedOffsets", "RuleOptions", "elbow_index"]


def elbow_index(robot: SerialRobot, q: Array) -> Array:
    """Angular distance ``(...)`` [rad] of the elbow angle ``q3 + atan2(d4, a3)`` (DH ``q (..., 6)``) from the
    elbow singularity {0, pi}: ``|elbow_trigger(robot, q, mode="exact").value|`` of
    :mod:`constraints.singularity`. In the factor's unit: ``|elbow| = hypot(a3, d4) · sin(index)`` [m]."""
    from constraints.singularity import elbow_trigger  # lazy: constraints imports casadi

    return np.abs(elbow_trigger(robot, q, 0.0, mode="exact").value)


@dataclass(frozen=True)
class RuleOptions:
    """Thresholds and offsets of §6.5 (angles [rad], distances [m]).

    Attributes:
        joint_threshold: Delta_theta_imin of Eq. 6-36 (0.2 deg, §7.3.1).
        joint_offset: Delta_theta_i of Eq. 6-37 (controller joint change).
        wrist_threshold: Delta_theta_5min of Eq. 6-13 (4.0 deg, §7.3.2).
        wrist_offset: Delta_theta_5 of Eq. 6-23.
        elbow_threshold, elbow_offset: Eq. 6-25 / 6-30 (threshold [rad] on the exact elbow angle, see
            :func:`elbow_index`; offset [m]).
        shoulder_threshold, shoulder_offset: Eq. 6-32 / 6-34.
        crank_margin: the offset is scaled down until every crank is this far inside its range.
    """

    joint_threshold: float = LIMIT_TRIGGER
    joint_offset: float = math.radians(4.0)
    wrist_threshold: float = WRIST_TRIGGER
    wrist_offset: float = math.radians(4.0)
    elbow_threshold: float = math.radians(3.0)
    elbow_offset: float = 0.010
    shoulder_threshold: float = 0.05
    shoulder_offset: float = 0.010
    crank_margin: float = 0.02


@dataclass(frozen=True)
class PlanTriggers:
    """Per sample of the bound plan, ``(N,) bool``: the plan itself inside the wrist, elbow (exact) and
    shoulder (thesis) trigger bands; a held offset is released once the plan leaves its trigger's band."""

    wrist: Array
    elbow: Array
    shoulder: Array


class RuleBasedOffsets:
    """§6.5 as written (see the module docstring). ``compensate`` is True."""

    name = "rule"
    compensate = True
    tracking = False
    uses_estimate = False
    repeats_outputs = True
    """An output object returned again has the same values (:meth:`decide` never writes one in place)."""

    def __init__(self, options: RuleOptions | None = None) -> None:
        self.options = options or RuleOptions()

    # ------------------------------------------------------------------ set-up
    def bind(self, cell: Cell, data: PlanData, dt: float) -> None:
        """Precompute the plan's trigger indices (release tests) and the limits."""
        self.cell = cell
        self.robot = cell.robot
        self.data = data
        lim = cell.robot.limits
        self.lower, self.upper = lim.lower.copy(), lim.upper.copy()
        self.Mdiag = np.diag(lim.M).copy()
        S = self.options
        J = data.J
        self._plan_near_upper = J >= self.upper - S.joint_threshold  # (N, 6)
        self._plan_near_lower = J <= self.lower + S.joint_threshold
        from constraints.singularity import elbow_trigger, shoulder_trigger, wrist_trigger

        q_plan = data.plan.q
        self._plan_wrist = wrist_trigger(self.robot, q_plan, S.wrist_threshold).active
        self._plan_elbow = elbow_trigger(self.robot, q_plan, S.elbow_threshold, mode="exact").active
        self._plan_shoulder = shoulder_trigger(self.robot, q_plan, S.shoulder_threshold, mode="thesis").active
        # per sample k: the plan near the shoulder axis in samples k-1 .. k+1 (the per-cycle test's window)
        sh = np.asarray(self._plan_shoulder, bool)
        near_sh = sh.copy()
        near_sh[1:] |= sh[:-1]
        near_sh[:-1] |= sh[1:]
        self._plan_shoulder_near = near_sh.tolist()
        self.T_world_platform = np.asarray(cell.T_world_platform, float)
        self.T_platform_world = inv_T(self.T_world_platform)
        self.T_world_robot = np.asarray(cell.T_world_robot, float)
        self._zero6 = np.zeros(6)
        self._arm = ArmFactors.from_robot(self.robot)  # scalar twin of the constraints' elbow angle
        self._upper_thr = (self.upper - S.joint_threshold).tolist()
        self._lower_thr = (self.lower + S.joint_threshold).tolist()
        self._wrist_thr, self._elbow_thr = float(S.wrist_threshold), float(S.elbow_threshold)
        self._elbow_distance = self._arm.elbow_distance
        self.reset(None)

    @property
    def plan_triggers(self) -> PlanTriggers:
        """The trigger bands of the plan given to :meth:`bind` (the release tests)."""
        return PlanTriggers(self._plan_wrist, self._plan_elbow, self._plan_shoulder)

    def reset(self, state: CellState | None) -> None:
        """Idle, target offset zero (the plan)."""
        from .scalar import PoseAlgebra

        self.mode = "idle"  # idle | hold | return
        self.trigger = ""
        self.joint = -1
        self.target = np.zeros(6)  # offset relative to the plan's platform pose
        self._alg = PoseAlgebra()
        self._out: PolicyOutput | None = None   # the last cycle's output (decide returns it while unchanged)

    # ------------------------------------------------------------------ helpers (trigger cycles only)
    def _rotated(self, pose: Array, axis_world: Array, angle: float) -> Array:
        """The platform pose turned by ``angle`` about ``axis_world`` through its own origin (Eq. 6-22)."""
        T = T_from_pose(pose)
        R_pw = self.T_platform_world[:3, :3]
        axis_p = R_pw @ axis_world
        R = so3_exp(axis_p * angle) @ T[:3, :3]
        out = pose.copy()
        out[3:] = euler_zyx_from_matrix(R)
        return out

    def _translated(self, pose: Array, dir_world: Array, dist: float) -> Array:
        out = pose.copy()
        out[:3] += (self.T_platform_world[:3, :3] @ dir_world) * dist
        return out

    def _predict_q(self, state: CellState, pose: Array) -> Array | None:
        """Serial joints after the compensation for the platform at ``pose`` (plan sample k_next)."""
        from kinematics.errors import UnreachableError
        from planner.simulate.servo import nearest_ik

        d = self.data
        T_wt = self.T_world_platform @ T_from_pose(pose)
        T_wt_plan = self.T_world_platform @ T_from_pose(d.plan.pose[state.k_next])
        T_rf = (
            inv_T(self.T_world_robot)
            @ T_wt
            @ inv_T(T_wt_plan)
            @ self.T_world_robot
            @ d.T_robot_flange[state.k_next]
        )
        try:
            return nearest_ik(self.robot, T_rf, state.q)
        except UnreachableError:
            return None

    def _fit_cranks(self, base: Array, target: Array) -> Array:
        """Scale the offset ``target - base`` down until the cranks are inside the range with margin."""
        P = self.cell.platform
        lim = P.params.theta_limit - self.options.crank_margin
        for f in (1.0, 0.75, 0.5, 0.25, 0.0):
            cand = base + f * (target - base)
            res = P.ik_detail(cand)
            if bool(np.all(res.reachable)) and float(np.abs(res.theta).max()) <= lim:
                return cand
        return base.copy()

    def _offset_for(self, state: CellState, kind: str, joint: int) -> Array:
        """Eq. 6-22 / 6-30 / 6-34 / 6-37 from the current measured state."""
        S = self.options
        F = self.robot.frames(state.q)  # DH frames 1..6 + flange, robot base
        R_wr = self.T_world_robot[:3, :3]
        pose = state.pose_cmd  # the platform pose the offset starts from
        if kind in ("joint", "wrist"):
            i = joint
            z_i = R_wr @ F[i, :3, 2]
            if kind == "wrist":
                dJ = S.wrist_offset if state.J[4] >= 0.0 else -S.wrist_offset  # sign(J5): away from zero
            else:
                dJ = -S.joint_offset if state.J[i] >= self.upper[i] - S.joint_threshold else S.joint_offset
            return self._rotated(pose, z_i, dJ / self.Mdiag[i])
        if kind == "elbow":
            y3 = R_wr @ F[2, :3, 1]
            cands = [self._translated(pose, y3, -S.elbow_offset), self._translated(pose, y3, S.elbow_offset)]
        else:  # shoulder
            x = np.array([1.0, 0.0, 0.0])
            cands = [
                self._translated(pose, x, S.shoulder_offset),
                self._translated(pose, x, -S.shoulder_offset),
            ]

        def score(q: Array | None) -> float:
            if q is None:
                return -1.0
            if kind == "elbow":
                return float(elbow_index(self.robot, q))
            from constraints.singularity import singularity_factors

            return abs(float(singularity_factors(self.robot, q).shoulder))

        s = [score(self._predict_q(state, c)) for c in cands]
        return cands[int(np.argmax(s))]

    def _fired(self, state: CellState) -> tuple[str, int]:
        J = state.J.tolist()
        up, lo = self._upper_thr, self._lower_thr
        if any(map(operator.ge, J, up)) or any(map(operator.le, J, lo)):
            for i in range(6):
                if J[i] >= up[i] or J[i] <= lo[i]:
                    return "joint", i
        if abs(J[4]) <= self._wrist_thr:  # wrist_trigger on the encoders
            return "wrist", 4
        if self._elbow_distance(state.q[2].item()) <= self._elbow_thr:  # elbow_trigger(mode="exact")
            return "elbow", 2
        return "", -1

    def _released(self, k: int) -> bool:
        kind, i = self.trigger, self.joint
        if kind == "joint":
            return not (self._plan_near_upper[k, i] or self._plan_near_lower[k, i])
        if kind == "wrist":
            return not self._plan_wrist[k]
        if kind == "elbow":
            return not self._plan_elbow[k]
        if kind == "shoulder":
            return not self._plan_shoulder[k]
        return True

    # ------------------------------------------------------------------ the cycle
    def decide(self, state: CellState) -> PolicyOutput:
        """One cycle of Fig. 6.12. A cycle that changes nothing (idle or returning without a trigger, held
        without a release) returns the previous cycle's output object again (its target is never written
        in place)."""
        out = self._out
        if self.mode == "hold":
            if self._released(state.k):
                self.mode = "return"
                self.target = np.zeros(6)
            elif out is not None:
                return out
        else:
            # the trigger tests of _fired, then the shoulder's (joint, wrist, elbow, shoulder: first wins)
            J = state.J.tolist()
            if (any(map(operator.ge, J, self._upper_thr)) or any(map(operator.le, J, self._lower_thr))
                    or abs(J[4]) <= self._wrist_thr
                    or self._elbow_distance(state.q.item(2)) <= self._elbow_thr
                    or (self._plan_shoulder_near[state.k] and self._shoulder_fired(state))):
                kind, i = self._fired(state)
                if kind == "":
                    kind, i = "shoulder", 0
                self.mode = "hold"
                self.trigger, self.joint = kind, i
                target = self._fit_cranks(state.pose_cmd, self._offset_for(state, kind, i))
                # the offset as a relative transform of the plan's pose of the commanded sample
                self.target = self._alg.relative(self.data.plan.pose[state.k], target, np.zeros(6))
            elif self.mode == "return" and max(map(abs, state.offset_cmd.tolist())) < 1e-10:
                self.mode = "idle"
                self.trigger = ""
            elif out is not None:
                return out
        label = (
            ""
            if self.mode == "idle"
            else (f"joint{self.joint + 1}" if self.trigger == "joint" else self.trigger)
        )
        if self.mode == "return":
            label += ":return"
        out = self._out = PolicyOutput(self.target, self._zero6, label)
        return out

    def _shoulder_fired(self, state: CellState) -> bool:
        # shoulder_trigger(mode="thesis") on the measured joints; only evaluated when the plan itself comes
        # near the axis, which the precomputed plan index tells
        if not self._plan_shoulder_near[state.k]:       # = self._plan_shoulder[k-1 : k+2].any()
            return False
        from constraints.singularity import shoulder_trigger

        return bool(
            shoulder_trigger(self.robot, state.q, self.options.shoulder_threshold, mode="thesis").active
        )
