"""The cell controller's API: :class:`OnlineCorrector` (thesis Fig. 6.1).

Built once from ``(cell, plan, policy)``: every set-up (plan frames, the policy's reference and solver,
the ruckig generator, the estimator's buffers) happens in the constructor. Then, each 8 ms cycle,
``step(measurement) -> Command``:

1. check the measurement (NaN or a wrong shape -> :attr:`Status.BAD_INPUT`, the last command again);
2. feed a delivered sensor frame to the :class:`PlatformPoseEstimator` (late or implausible frames are
   rejected there) and estimate the platform pose now;
3. ask the policy for the platform target; if it failed (QP infeasible / out of budget) use the policy's
   fallback — for the QP its last rate, decaying — (:attr:`Status.FALLBACK`);
4. shape the move with the :class:`PlatformMover` (ruckig) and check the result's cranks: inside the range
   (with margin) and within one cycle's crank rate of the last command (a longer step is shortened once);
   a pose that fails is never commanded, the last safe one is held (:attr:`Status.HOLD`);
5. the compensation pose (Eq. 6-45) for the next plan sample: the serial robot's corrected flange target
   and the DPM correction relative to the plan.

Deterministic: no clocks, no randomness; the same measurements give the same commands.
"""

from __future__ import annotations

import math

import numpy as np

from kinematics.errors import InvalidInputError
from kinematics.transforms import inv_T

from ._fast import T_from_pose_into, all_finite, euler_zyx, pose_error_into
from .compensation import CompensationPose, PlatformPoseEstimator
from .moves import PlatformMover
from .policy import CellState, Command, Measurement, PlanData, Policy, Status

Array = np.ndarray

__all__ = ["OnlineCorrector"]


class OnlineCorrector:
    """``step(Measurement) -> Command`` every cycle (see the module docstring).

    Args:
        cell: the :class:`kinematics.cell.Cell`.
        plan: the offline :class:`planner.plan.Plan` (its ``dt`` is the cycle).
        policy: a :class:`planner.online.policy.Policy` (``NoCorrection``, ``RuleBasedOffsets``,
            ``QpOffsets``).
        platform_delay: cycles from a platform command to the pose (link + servo feed-forward).
        crank_margin: commanded cranks stay this far inside ±theta_limit [rad].
    """

    def __init__(self, cell, plan, policy: Policy, *, platform_delay: int = 1, crank_margin: float = 0.005):
        if not isinstance(policy, Policy):
            raise InvalidInputError(f"policy: expected a Policy (NoCorrection, RuleBasedOffsets, QpOffsets), "
                                    f"got {type(policy).__name__}")
        if plan.n < 2:
            raise InvalidInputError(f"plan: needs at least 2 samples, got {plan.n}")
        self.cell, self.plan, self.policy = cell, plan, policy
        self.dt = plan.dt
        self.data = PlanData.build(cell, plan)
        policy.bind(cell, self.data, self.dt)
        self.mover = PlatformMover(cell.platform, self.dt)
        self.estimator = PlatformPoseEstimator(cell.T_world_platform, self.dt, delay=platform_delay)
        self.comp = CompensationPose(cell, self.data)
        self.T_world_platform = np.asarray(cell.T_world_platform, float)
        self.T_platform_world = inv_T(self.T_world_platform)
        self._theta_lim = cell.platform.params.theta_limit - crank_margin
        self._crank_step = cell.platform.params.velocity * self.dt     # [rad] per cycle
        self._pending_pose = np.zeros(6)
        self._use_pending = False
        self._shortened = 0
        self.state = CellState(self.data)
        self._T_top = np.eye(4)
        self._T_wt = np.eye(4)
        self._T_pt = np.eye(4)
        self._corr = np.zeros(6)
        self._MT_q = np.ascontiguousarray(cell.robot.limits.M)
        self._c_J = np.asarray(cell.robot.limits.c, float)
        self._zero6 = np.zeros(6)
        self._uses_estimate = bool(getattr(policy, "uses_estimate", True))
        self._phi_step = np.r_[np.diff(plan.phi), 0.0].tolist()
        self.reset()

    # ------------------------------------------------------------------ run control
    def reset(self, q0: Array | None = None, pose0: Array | None = None, phi0: float | None = None) -> None:
        """Start (again) at the plan's first sample, or at ``q0 (6,)``, ``pose0 (6,)``, ``phi0``."""
        p = self.plan
        st = self.state
        st.q[:] = p.q[0] if q0 is None else q0
        st.J[:] = self.cell.robot.controller_from_dh(st.q)
        st.J_prev[:] = st.J
        st.phi = float(p.phi[0] if phi0 is None else phi0)
        pose = np.array(p.pose[0] if pose0 is None else pose0, float)
        st.pose[:] = pose
        st.pose_cmd[:] = pose
        st.theta[:] = self.cell.platform.ik(pose)
        st.k = st.k_next = 0
        self.estimator.reset(pose, 0)
        self.mover.reset(pose)
        self._safe_pose = pose.copy()
        self._safe_theta = st.theta.copy()
        self._checked_pose = pose.copy()
        self._checked_list = pose.tolist()
        self._cmd_list = []
        self._T_wt_cmd = np.eye(4)
        self.policy.reset(st)
        self.last: Command | None = None
        self._counts = [0] * len(Status)

    @property
    def counts(self) -> dict[str, int]:
        """How many cycles ended with each :class:`Status` since :meth:`reset`."""
        return {s.name: self._counts[int(s)] for s in Status}

    # ------------------------------------------------------------------ helpers
    def _crank_ok(self, pose: Array) -> bool:
        """The commanded pose's cranks inside the range and within one cycle's crank rate of the last
        safe command; a too-fast step is shortened once (the mover restarts from it)."""
        pl = pose.tolist()
        if pl == self._checked_list:
            return True
        ik = self.cell.platform.ik
        try:
            th = ik(pose)
        except Exception:          # noqa: BLE001 - unreachable (or invalid) pose: not safe
            return False
        tl = th.tolist()
        if max(abs(v) for v in tl) > self._theta_lim:
            return False
        step = max(abs(a - b) for a, b in zip(tl, self._safe_theta.tolist()))
        if step > self._crank_step:
            f = 0.95 * self._crank_step / step
            pose = self._safe_pose + f * (pose - self._safe_pose)
            try:
                th = ik(pose)
            except Exception:      # noqa: BLE001
                return False
            tl = th.tolist()
            if max(abs(v) for v in tl) > self._theta_lim or \
                    max(abs(a - b) for a, b in zip(tl, self._safe_theta.tolist())) > self._crank_step:
                return False
            self.mover.reset(pose)
            self._shortened += 1
            pl = pose.tolist()
            self._pending_pose[:] = pose
            self._use_pending = True
        self._checked_pose[:] = pose
        self._checked_list = pl
        self._safe_theta[:] = th
        return True

    def _bad(self, m: Measurement) -> bool:
        try:
            q = m.q
            if not isinstance(q, np.ndarray):
                q = np.asarray(q, float)
            if q.shape != (6,) or not all_finite(q):
                return True
            if not (math.isfinite(float(m.t)) and math.isfinite(float(m.phi))):
                return True
            th = m.theta
            if th is not None and (np.shape(th) != (6,) or not all_finite(np.asarray(th, float))):
                return True
        except (TypeError, ValueError):
            return True
        return False

    def _emit(self, status: Status, k: int, t: float, trigger: str, info) -> Command:
        st = self.state
        kn = st.k_next
        d = self.data
        if self.policy.compensate:
            T_wt = self.estimator.estimate(k + 1, self._T_wt)
            phi = st.phi + (self._phi_step[k] if kn > k else 0.0)
            T_rf = self.comp.flange_target(kn, T_wt, phi)
        else:
            T_rf = d.T_robot_flange[kn].copy()
        pose_error_into(d.T_robot_flange[kn], T_rf, self._corr)
        self._counts[status] += 1
        cmd = Command(float(t), kn, self._safe_pose.copy(), self._safe_theta.copy(), T_rf, self._corr.copy(),
                      status, trigger, info)
        self.last = cmd
        return cmd

    # ------------------------------------------------------------------ the cycle
    def step(self, m: Measurement) -> Command:
        """One cycle (see the module docstring)."""
        st = self.state
        if self._bad(m):
            if self.last is None:
                return self._emit(Status.BAD_INPUT, st.k, float("nan"), "", None)
            self._counts[Status.BAD_INPUT] += 1
            last = self.last
            return Command(last.t, last.k, last.platform_pose.copy(), last.platform_theta.copy(),
                           last.T_robot_flange.copy(), last.correction.copy(), Status.BAD_INPUT, last.trigger, None)
        n = self.data.n
        k = round(float(m.t) / self.dt)
        k = min(max(k, 0), n - 1)
        st.t = float(m.t)
        st.k = k
        st.k_next = min(k + 1, n - 1)
        st.J_prev[:] = st.J
        st.q[:] = m.q
        np.dot(self._MT_q, st.q, out=st.J)
        st.J += self._c_J
        st.phi = float(m.phi)
        est = self.estimator
        fr = m.frame
        if fr is not None:
            try:
                T = np.asarray(fr.T, float)
                if T.shape == (4, 4):
                    est.feed(T, float(fr.stamp), k)
            except (TypeError, ValueError, AttributeError):
                pass
        if self._uses_estimate:
            T_wt = est.estimate(k, self._T_wt)
            T_pt = np.dot(self.T_platform_world, T_wt, out=self._T_pt)
            st.pose[:3] = T_pt[:3, 3]
            st.pose[3:] = euler_zyx(T_pt[:3, :3])
            st.T_world_top[:] = T_wt
        else:
            st.pose[:] = self._safe_pose
        if m.theta is not None:
            st.theta[:] = m.theta
        else:
            st.theta[:] = self._safe_theta
        st.pose_cmd[:] = self._safe_pose
        z6 = self._zero6
        if k >= n - 1:
            status, trigger, info = Status.FINISHED, "", None
            target = self._safe_pose
            pose = self.mover.move_to(target) if not self.policy.tracking else self.mover.track(target, z6)
        else:
            out = self.policy.decide(st)
            trigger, info = out.trigger, out.info
            status = Status.OK
            if not (all_finite(out.target) and all_finite(out.target_velocity)):
                status = Status.FALLBACK
                pose = self.mover.track(self._safe_pose, z6) if self.policy.tracking else \
                    self.mover.move_to(self._safe_pose)
            elif not out.ok:
                # the policy's own fallback (QP: its last rate, decaying), still shaped and checked
                status = Status.FALLBACK
                pose = self.mover.track(out.target, out.target_velocity, out.target_acceleration) \
                    if self.policy.tracking else self.mover.move_to(out.target)
            elif self.policy.tracking:
                pose = self.mover.track(out.target, out.target_velocity, out.target_acceleration)
            else:
                pose = self.mover.move_to(out.target)
        self._use_pending = False
        if self._crank_ok(pose):
            self._safe_pose[:] = self._pending_pose if self._use_pending else pose
        else:
            status = Status.HOLD
            self.mover.reset(self._safe_pose)
        sl = self._safe_pose.tolist()
        if sl != self._cmd_list:                      # the commanded frame changes only when the pose does
            T_cmd = T_from_pose_into(self._safe_pose, self._T_top)
            np.matmul(self.T_world_platform, T_cmd, out=self._T_wt_cmd)
            self._cmd_list = sl
        est.push_command(k, self._T_wt_cmd)
        return self._emit(status, k, m.t, trigger, info)
