"""The cell controller's API: :class:`OnlineCorrector` (thesis Fig. 6.1).

Built once from ``(cell, plan, policy)``: every set-up (plan frames, the policy's reference and solver,
the ruckig generator, the estimator's buffers, the supervisor) happens in the constructor, which also checks
that the plan was made for this cell (its roller poses are those of the cell's kinematics) and that the
policy object serves no other corrector. Then, each 8 ms cycle, ``step(measurement) -> Command``:

1. **plausibility**, before anything else: the measurement is a :class:`Measurement` with finite values of
   the right shapes; its time is later than the last good one and within one cycle of the expected (the
   last good time plus the cycles called since: one missed cycle is fine, a jump is not); the serial
   encoders, the spindle and the cranks moved no more than the machines can in the elapsed cycles since the
   last good read. Anything else -> :attr:`Status.BAD_INPUT` with the last safe command repeated (its
   correction unchanged) and ``info["reason"]``; the estimator records that the held command stayed in
   force (no hole in its history). Never an exception in the loop: an internal error holds too.
2. a delivered sensor frame goes to the :class:`PlatformPoseEstimator` (gated there) and the platform pose
   is estimated now; a frame of the serial tool (``Measurement.serial_frame``) goes to its serial estimator;
3. the policy gives the platform's target **offset relative to the plan** (a relative transform composed on
   the plan's pose of the next sample; zero = the plan); a failed policy cycle uses its fallback
   (:attr:`Status.FALLBACK`);
4. the :class:`PlatformMover` (ruckig) shapes the *offset*, so the plan's own platform motion passes
   unshaped; the commanded pose is ``plan.pose[k+1] ∘ offset``;
5. the compensation pose (Eq. 6-45) for the next plan sample gives the serial robot's flange target;
6. the :class:`SafetySupervisor`, last: the platform pose (cranks in range, leg tangency, crank rates; a too
   fast crank step is shortened once) and the flange target (nearest-branch IK, joint limits, joint rates,
   the wrist zone). A failing platform pose is replaced by the last safe one (the serial target is then
   computed for it); a failing serial target holds the last safe *pair* (:attr:`Status.HOLD`,
   ``info["reason"]`` names the check).

Timing (:class:`Command`): the step of cycle ``k`` returns the set-point for plan sample ``k + 1``.
Deterministic: no clocks, no randomness; the same measurements give the same commands.
"""

from __future__ import annotations

import math
import weakref
from typing import TYPE_CHECKING

import numpy as np

from kinematics.errors import InvalidInputError
from kinematics.transforms import inv_T, pose_error

from . import fast_cycle as fc
from .compensation import CompensationPose, PlatformPoseEstimator, ToolFrameEstimator
from .moves import PlatformMover
from .policy import CellState, Command, Measurement, PlanData, Policy, Status
from .scalar import PoseAlgebra, T_from_pose_into, all_finite, euler_zyx, pose_error_into
from .supervisor import SafetySupervisor

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell
    from planner.plan import Plan

Array = np.ndarray

__all__ = ["OnlineCorrector"]

ENCODER_TOL = 2e-3
"""Slack on the encoder plausibility bounds [rad] (above encoder noise and quantisation; assumption)."""
_tuple_new = tuple.__new__
_OK, _FALLBACK, _FINISHED = Status.OK, Status.FALLBACK, Status.FINISHED   # (an enum's attribute: ~0.15 us)
_F64 = np.dtype(np.float64)   # the compiled cycle's dtype (a dtype compares faster with a dtype than a type)
PLAN_CELL_TOL = (5e-4, 5e-3)
"""A plan matches the cell when its roller poses are reproduced to 0.5 mm / 0.005 rad (assumption)."""


class OnlineCorrector:
    """``step(Measurement) -> Command`` every cycle (see the module docstring).

    Args:
        cell: the :class:`kinematics.cell.Cell`.
        plan: the offline :class:`planner.plan.Plan` (its ``dt`` is the cycle), made for ``cell``.
        policy: a :class:`planner.online.policy.Policy` (``NoCorrection``, ``RuleBasedOffsets``,
            ``QpOffsets``), bound to this corrector only.
        platform_delay: cycles from a platform command to the pose (link + servo feed-forward).
        supervisor: the safety supervisor (default: :class:`SafetySupervisor` with
            :data:`constraints.safe_set.SUPERVISOR`), bound to this corrector only.
        estimator: the platform pose estimator (default :class:`PlatformPoseEstimator`), bound to this
            corrector only.

    Raises:
        InvalidInputError: not a policy; a plan of fewer than 2 samples; a plan whose roller poses this
            cell's kinematics does not reproduce (made for another cell; names the sample and the error); a
            policy, supervisor or estimator already bound to another corrector.
    """

    def __init__(self, cell: Cell, plan: Plan, policy: Policy, *, platform_delay: int = 1,
                 supervisor: SafetySupervisor | None = None, estimator: PlatformPoseEstimator | None = None):
        if not isinstance(policy, Policy):
            raise InvalidInputError(f"policy: expected a Policy (NoCorrection, RuleBasedOffsets, QpOffsets), "
                                    f"got {type(policy).__name__}")
        if plan.n < 2:
            raise InvalidInputError(f"plan: needs at least 2 samples, got {plan.n}")
        self._check_plan(cell, plan)
        # each keeps per-corrector state (the compiled cycle keeps the supervisor's and estimators' state in
        # this corrector's buffers): one corrector per object
        given = (("policy", policy), ("supervisor", supervisor), ("estimator", estimator))
        for what, obj in given:
            owner = getattr(obj, "_coafp_corrector", None)
            if owner is not None and owner() is not None:
                raise InvalidInputError(f"{what}: this {type(obj).__name__} object is already bound to "
                                        f"another OnlineCorrector; give each corrector its own {what} object")
        self.cell, self.plan, self.policy = cell, plan, policy
        self.dt = plan.dt
        self.data = PlanData.build(cell, plan)
        policy.bind(cell, self.data, self.dt)
        self.mover = PlatformMover(cell.platform, self.dt)
        self.estimator = estimator or PlatformPoseEstimator(cell.T_world_platform, self.dt,
                                                            delay=platform_delay,
                                                            T_world_robot=cell.T_world_robot)
        self._T_fr = np.asarray(cell.T_flange_roller, float)      # the serial tool frame F_t^S = the roller
        self.supervisor = supervisor or SafetySupervisor(cell, self.dt)
        for obj in (policy, self.supervisor, self.estimator):
            setattr(obj, "_coafp_corrector", weakref.ref(self))  # noqa: B010 - a marker of no protocol
        self.comp = CompensationPose(cell, self.data)
        self.T_world_platform = np.asarray(cell.T_world_platform, float)
        self.T_platform_world = inv_T(self.T_world_platform)
        self._alg = PoseAlgebra()
        # the compiled common cycle's one buffer B (constants, state, scratch; fast_cycle's layout) and I (the
        # histories' cycles): the per-cycle vectors, and the supervisor's, estimators' and compensation's
        # state, are views of them
        est, ser, sup, comp = self.estimator, self.estimator.serial, self.supervisor, self.comp
        self._owned = (type(sup) is SafetySupervisor and type(est) is PlatformPoseEstimator
                       and type(ser) is ToolFrameEstimator and type(comp) is CompensationPose)
        H, Hs = (est._H, ser._H) if self._owned else (0, 0)
        ik = cell.robot.ik_kernel_args()
        n_kc = 0 if ik is None else int(ik[0].size)
        B = self._B = np.zeros(fc.buffer_size(n_kc, H, Hs))
        I = self._I = np.zeros(H + Hs, dtype=np.int64)  # noqa: E741
        B[fc.B_N], B[fc.B_H], B[fc.B_HS] = plan.n, H, Hs
        B[fc.B_OKC], B[fc.B_NKC] = fc.B_FIXED, n_kc
        B[fc.B_OHIST] = fc.B_FIXED + n_kc
        B[fc.B_OSHIST] = fc.B_FIXED + n_kc + 16 * H
        if self._owned:
            o, os_ = fc.B_FIXED + n_kc, fc.B_FIXED + n_kc + 16 * H
            est.use_buffers(B[fc.O_PE:fc.O_PE + 23], B[o:o + 16 * H].reshape(H, 4, 4), I[:H])
            ser.use_buffers(B[fc.O_SE:fc.O_SE + 23], B[os_:os_ + 16 * Hs].reshape(Hs, 4, 4), I[H:])
            sup.use_buffer(B[fc.O_SUP:fc.O_SUP + 24].reshape(4, 6))
            comp.use_buffer(B[fc.O_RZT:fc.O_RZT + 16].reshape(4, 4), B[fc.O_PHIA:fc.O_PHIA + 1])
        S = self._S = B[fc.O_ST:fc.O_ST + 6 * fc.ST_ROWS].reshape(fc.ST_ROWS, 6)
        T_wt_est = B[fc.O_TWT:fc.O_TWT + 16].reshape(4, 4)
        T_wt_est[:] = np.eye(4)
        self.state = CellState(self.data, q=S[fc.ST_Q], J=S[fc.ST_J], J_prev=S[fc.ST_JPREV],
                               theta=S[fc.ST_THETA], pose_cmd=S[fc.ST_POSECMD], offset_cmd=S[fc.ST_OFFCMD],
                               theta_cmd=S[fc.ST_THCMD], pose=S[fc.ST_POSE], T_world_top=T_wt_est)
        self._safe_pose, self._safe_offset, self._safe_theta = S[fc.ST_SAFE_POSE], S[fc.ST_SAFE_OFF], \
            S[fc.ST_SAFE_TH]
        self._theta_good, self._J_good, self._q_good = S[fc.ST_TH_GOOD], S[fc.ST_J_GOOD], S[fc.ST_Q_GOOD]
        self._J_m = B[fc.O_JM:fc.O_JM + 6]
        self._W4 = B[fc.O_W4:fc.O_W4 + 80].reshape(5, 4, 4)   # scratch; [4] = the last T_world_top cmd
        self._T_top = np.eye(4)
        self._T_wt = np.eye(4)
        self._T_pt = B[fc.O_TPT:fc.O_TPT + 16].reshape(4, 4)
        self._T_pt[:] = np.eye(4)
        self._T_wt_cmd = self._W4[4]
        self._corr = B[fc.O_CORR:fc.O_CORR + 6]
        self._safe_T_rf = B[fc.O_TRF:fc.O_TRF + 16].reshape(4, 4)
        # the attach calls after the buffers: a policy may keep views of the estimator's / supervisor's arrays
        attach = getattr(policy, "attach_serial_estimator", None)
        if callable(attach) and policy.compensate:
            attach(ser)                        # a policy that linearises the roller sees the bias removed
        attach_sup = getattr(policy, "attach_supervisor", None)
        if callable(attach_sup):
            attach_sup(sup)                    # a policy that linearises at the commanded joints reads them
        self._corr_t = np.zeros(6)
        self._corr_for: Array | None = None
        self._pose = np.zeros(6)
        self._off = np.zeros(6)
        self._MT_q = np.ascontiguousarray(cell.robot.limits.M)
        self._c_J = np.asarray(cell.robot.limits.c, float)
        self._jrate = cell.robot.limits.velocity * self.dt
        self._jrate_l = self._jrate.tolist()
        self._crate = cell.platform.params.velocity * self.dt
        self._srate = float(cell.spindle.velocity) * self.dt
        self._zero6 = np.zeros(6)
        self._uses_estimate = bool(getattr(policy, "uses_estimate", True))
        # a policy whose repeated output object has the same values (Policy's optional ``repeats_outputs``):
        # the lists and the finiteness verdict of the last new one are used again
        self._repeats = bool(getattr(policy, "repeats_outputs", False))
        self._out_prev: object = None
        self._out_lists: tuple[list[float], list[float], bool] = ([], [], False)
        self._phi_step = np.r_[np.diff(plan.phi), 0.0].tolist()
        self._plan_pose = plan.pose
        # per plan sample: T(pose), T_world_top, the offset of the plan's pose from itself (what a cycle at
        # the plan's pose computes: its rounding, not exactly zero), the supervisor's pose-only checks
        T_top, T_wt = self.data.T_platform_top, self.data.T_world_top
        assert T_top is not None and T_wt is not None       # PlanData.build fills them
        self._T_plan: Array = T_top
        self._T_wt_plan: Array = T_wt
        self._off_plan = np.zeros((plan.n, 6))
        for i in range(plan.n):
            self._alg.relative(plan.pose[i], plan.pose[i], self._off_plan[i], T_a=self._T_plan[i])
        self.supervisor.plan_platform(plan.pose)
        self._fast: tuple | None = None       # the compiled common cycle: looked up at the first step
        self._PC = np.zeros((0, fc.PC_SIZE))
        self._fast_C = np.zeros(0)
        self._jfast = False
        self._n = plan.n
        self.reset()

    def _fast_setup(self) -> tuple | None:
        """The compiled common cycle's kernels and constant tables (:mod:`planner.online.fast_cycle`), or
        ``None`` (no numba, or a supervisor / estimator / compensation without the compiled paths)."""
        sup, est, comp = self.supervisor, self.estimator, self.comp
        ser = est.serial
        if not (self._owned and sup._fast):
            return None
        kern = fc.fast_cycle_kernels()
        if kern is None or comp._flange_fast_fn() is None:
            return None
        args = sup.serial_kernel_args()
        if args is None:
            return None
        n = self.data.n
        PC = np.zeros((n, fc.PC_SIZE))
        PC[:, fc.PC_POSE:fc.PC_POSE + 6] = self._plan_pose
        PC[:, fc.PC_TPLAN:fc.PC_TPLAN + 16] = self._T_plan.reshape(n, 16)
        PC[:, fc.PC_OFF:fc.PC_OFF + 6] = self._off_plan
        PC[:, fc.PC_TWT:fc.PC_TWT + 16] = self._T_wt_plan.reshape(n, 16)
        for i, (failed, tl) in enumerate(sup._plan_static):
            if not failed and tl is not None:
                PC[i, fc.PC_OK] = 1.0
                PC[i, fc.PC_TL:fc.PC_TL + 6] = tl
        PC[:, fc.PC_PSI:fc.PC_PSI + 16] = comp.psi.reshape(n, 16)
        PC[:, fc.PC_PSIRF:fc.PC_PSIRF + 16] = comp._psi_rf.reshape(n, 16)
        PC[:, fc.PC_TRF:fc.PC_TRF + 16] = self.data.T_robot_flange.reshape(n, 16)
        PC[:, fc.PC_PHISTEP] = self._phi_step
        B = self._B
        C = B[:fc.C_SIZE]
        C[fc.C_TWP:fc.C_TWP + 16] = self.T_world_platform.ravel()
        C[fc.C_TPW:fc.C_TPW + 16] = self.T_platform_world.ravel()
        C[fc.C_TRW:fc.C_TRW + 16] = comp.T_robot_world.ravel()
        C[fc.C_TRFL:fc.C_TRFL + 16] = comp.T_roller_flange.ravel()
        C[fc.C_TFR:fc.C_TFR + 16] = self._T_fr.ravel()
        C[fc.C_CRATE] = sup._crate
        C[fc.C_DELAY] = est.delay
        C[fc.C_COMP] = 1.0 if self.policy.compensate else 0.0
        C[fc.C_JRATE:fc.C_JRATE + 6] = self._jrate
        C[fc.C_PCRATE] = self._crate
        C[fc.C_SRATE] = self._srate
        C[fc.C_ENC] = ENCODER_TOL
        C[fc.C_DT] = self.dt
        C[fc.C_EST] = 1.0 if self._uses_estimate else 0.0
        C[fc.C_TTM:fc.C_TTM + 16] = comp.T_top_mandrel.ravel()
        C[fc.C_PRATE:fc.C_PRATE + 6] = est._rate
        C[fc.C_SRATEB:fc.C_SRATEB + 6] = ser._rate
        M = self._MT_q
        if np.array_equal(M, sup._MT) and np.array_equal(self._c_J, sup._c):
            C[fc.C_M:fc.C_M + 36] = M.ravel()
            C[fc.C_CJ:fc.C_CJ + 6] = self._c_J
            # every order of each row's sum is the same (numpy's): at most two entries, all 0 or +-1
            C[fc.C_JFAST] = float(bool(np.isin(M, (-1.0, 0.0, 1.0)).all()
                                       and ((M != 0.0).sum(axis=1) <= 2).all()))
        kc = args[0]
        C[fc.C_LIM] = self.cell.platform.params.theta_limit
        C[fc.C_THLIM] = sup._theta_lim
        C[fc.C_TMIN] = sup._margins.min_tangency
        if kc.size != B[fc.B_NKC]:
            return None
        B[fc.B_FIXED:fc.B_FIXED + kc.size] = kc
        B[fc.O_SC:fc.O_SC + 62] = sup._sc
        a = sup._margins.kernel_constants()   # the platform's T, A, U, r, rl, br, co, so
        # one (6, 15) table: T, A, crank_dir (3 columns each), r, r^2 - L^2, branch, cos, sin theta_offset, L
        B[fc.O_MARGS:fc.O_MARGS + 90] = np.column_stack([*a[4:12], a[13]]).ravel()
        self._PC = PC
        self._fast_C = C
        self._jfast = bool(C[fc.C_JFAST])
        return kern

    @staticmethod
    def _check_plan(cell: Cell, plan: Plan) -> None:
        name = (plan.meta.get("cell") or {}).get("name") if isinstance(plan.meta.get("cell"), dict) else None
        if name is not None and getattr(cell, "name", None) is not None and name != cell.name:
            raise InvalidInputError(f"plan: made for cell {name!r}, the corrector's cell is {cell.name!r}")
        idx = np.unique(np.linspace(0, plan.n - 1, min(plan.n, 16)).round().astype(int))
        T = cell.roller_in_mandrel(plan.q[idx], plan.pose[idx], plan.phi[idx])
        for j, i in enumerate(idx):
            e = pose_error(T[j], plan.T_mandrel_roller[i])
            dp, dw = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            if dp > PLAN_CELL_TOL[0] or dw > PLAN_CELL_TOL[1]:
                raise InvalidInputError(
                    f"plan: sample {int(i)}: the cell's kinematics puts the roller {dp * 1e3:.3f} mm / "
                    f"{math.degrees(dw):.3f} deg from the plan's T_mandrel_roller (a plan for another "
                    f"cell, or joints in another convention?)")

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
        st.theta_cmd[:] = st.theta
        self._alg.relative(p.pose[0], pose, st.offset_cmd)
        st.k = st.k_next = 0
        self.estimator.reset(pose, 0)
        self.mover.reset(st.offset_cmd)
        self.supervisor.reset(st.q, pose)
        self._safe_pose[:] = pose
        self._safe_theta[:] = st.theta
        self._safe_offset[:] = st.offset_cmd
        self._safe_T_rf[:] = self.comp.flange_target(0,
                                                  self.T_world_platform @ T_from_pose_into(pose, np.eye(4)),
                                                  st.phi) if self.policy.compensate else \
            self.data.T_robot_flange[0].copy()
        self._T_wt_cmd[:] = self.T_world_platform @ T_from_pose_into(pose, self._T_top)
        self.estimator.serial.reset_frames(self._safe_T_rf @ self._T_fr, 0)
        self.policy.reset(st)
        # plausibility: the last good read and when it was
        self._t_good = -self.dt               # the first step is expected at t = 0
        self._k_good = -1
        self._since = 0
        self._set_q_good(st.q)
        self._phi_good = st.phi
        self._theta_good[:] = st.theta
        pose_error_into(self.data.T_robot_flange[0], self._safe_T_rf, self._corr)
        self.last: Command = Command(0.0, 0, self._safe_pose.copy(), self._safe_theta.copy(),
                                     self._safe_T_rf.copy(),
                                     self._corr.copy(), Status.OK, "", None)
        self._first = True
        self._out_prev = None
        self._counts = [0] * len(Status)

    # the last good read's time [s], cycle, cycles called since, spindle [rad]: slots of the compiled cycle's
    # buffer (it commits them)
    def _bslot(i: int, conv: type = float) -> property:  # type: ignore[misc]  # noqa: N805 - a property factory
        return property(lambda self: conv(self._B[i]), lambda self, v: self._B.__setitem__(i, v))

    _t_good = _bslot(fc.B_TGOOD)
    _k_good = _bslot(fc.B_KGOOD, int)
    _since = _bslot(fc.B_SINCE, int)
    _phi_good = _bslot(fc.B_PHIGOOD)
    del _bslot

    @property
    def counts(self) -> dict[str, int]:
        """How many cycles ended with each :class:`Status` since :meth:`reset`."""
        return {s.name: self._counts[int(s)] for s in Status}

    @property
    def holds(self) -> dict[str, int]:
        """Cycles held by the supervisor, per failed check, since :meth:`reset`."""
        return dict(self.supervisor.holds)

    # ------------------------------------------------------------------ plausibility
    def _implausible(self, m: Measurement) -> str:
        """``""`` if ``m`` is usable, else why not."""
        if not isinstance(m, Measurement):
            return f"measurement: expected a Measurement, got {type(m).__name__}"
        try:
            q = m.q if isinstance(m.q, np.ndarray) else np.asarray(m.q, float)
            if q.shape != (6,) or not all_finite(q):
                return "q: expected 6 finite serial encoder values [rad]"
            t, phi = float(m.t), float(m.phi)
            if not (math.isfinite(t) and math.isfinite(phi)):
                return "t/phi: non-finite"
            th = m.theta
            if th is not None:
                th = np.asarray(th, float)
                if th.shape != (6,) or not all_finite(th):
                    return "theta: expected 6 finite crank encoder values [rad] or None"
        except (TypeError, ValueError):
            return "measurement: fields of the wrong type"
        dt = self.dt
        if t <= self._t_good:
            return f"t: {t:.6f} s is not later than the last good cycle's {self._t_good:.6f} s"
        expected = self._t_good + dt * (self._since + 1)
        if abs(t - expected) > dt * (1.0 + 1e-6):
            return f"t: {t:.6f} s is more than one cycle from the expected {expected:.6f} s"
        n = max(round((t - self._t_good) / dt), 1)
        # scalar arithmetic on the 6-vectors (the same IEEE operations as numpy's elementwise ones)
        self._J_m[:] = self._MT_q @ q + self._c_J
        J = self._J_m.tolist()
        J_good = self._J_good.tolist()
        f = 1.5 * n
        jump = [abs(a - b) - (f * r + ENCODER_TOL) for a, b, r in zip(J, J_good, self._jrate_l)]
        mx = max(jump)
        if mx > 0.0:
            i = jump.index(mx)                  # the first largest, as np.argmax
            return f"q: J{i + 1} moved {math.degrees(abs(J[i] - J_good[i])):.3f} deg in {n} cycle(s)"
        if abs(phi - self._phi_good) > 1.5 * n * self._srate + ENCODER_TOL:
            return f"phi: the spindle moved {abs(phi - self._phi_good):.4f} rad in {n} cycle(s)"
        if th is not None:
            tol = f * self._crate + ENCODER_TOL
            d = [abs(a - b) - tol for a, b in zip(th.tolist(), self._theta_good.tolist())]
            mx = max(d)
            if mx > 0.0:
                return f"theta: crank {d.index(mx) + 1} moved beyond its rate in {n} cycle(s)"
        return ""

    def _set_q_good(self, q: Array) -> None:
        """The last good serial encoder read ``q (6,)`` and its controller joints (as :meth:`_implausible`
        computes them)."""
        self._q_good[:] = q
        self._J_good[:] = self._MT_q @ self._q_good + self._c_J

    def _repeat(self, status: Status, reason: str) -> Command:
        """The last safe command again (its correction unchanged), the held platform recorded for this
        cycle."""
        self._since += 1
        self.estimator.push_command(self._k_good + self._since, self._T_wt_cmd)
        self.estimator.serial.push_command_product(self._k_good + self._since, self.last.T_robot_flange,
                                                   self._T_fr)
        self._counts[status] += 1
        last = self.last
        return Command(last.t, last.k, last.platform_pose.copy(), last.platform_theta.copy(),
                       last.T_robot_flange.copy(), last.correction.copy(), status, last.trigger, {"reason":
                       reason})

    # ------------------------------------------------------------------ the cycle
    def step(self, m: Measurement) -> Command:
        """One cycle (see the module docstring). Never raises.

        The common cycle runs compiled (:mod:`planner.online.fast_cycle`: plausibility, then after the policy
        and the mover the platform command, the flange target, the supervisor's checks and the commit); any
        other cycle (an implausible input, a failed check, ...) runs the Python reference path, which
        computes the same commands (tested)."""
        fast = self._fast
        if fast is None:
            try:
                fast = self._fast_setup() or ()
            except Exception:             # noqa: BLE001 - no compiled path (e.g. numba failing): the reference
                fast = ()
            self._fast = fast
        if fast and type(m) is Measurement:
            q, th = m.q, m.theta
            f64 = _F64
            if type(q) is np.ndarray and q.dtype == f64 and q.shape == (6,) and (
                    th is None or (type(th) is np.ndarray and th.dtype == f64 and th.shape == (6,))):
                # the estimate of a cycle without a sensor frame is computed in the plausibility call
                est = self._uses_estimate and m.frame is None
                try:
                    t, phi = float(m.t), float(m.phi)
                    k = round(t / self.dt)
                except (TypeError, ValueError, OverflowError):
                    return self.step_reference(m)
                n1 = self._n - 1
                k = 0 if k < 0 else (n1 if k > n1 else k)    # min(max(k, 0), n - 1), without the calls
                if not self._jfast:
                    Jm = self._J_m
                    np.add(np.matmul(self._MT_q, q, out=Jm), self._c_J, out=Jm)
                if (fast[2](q, q if th is None else th, th is not None, t, phi, self._B, self._I, k) if est
                        else fast[0](q, q if th is None else th, th is not None, t, phi, self._B)) == 0:
                    try:
                        return self._cycle(m, t, True, est, k, phi)
                    except Exception as exc:  # noqa: BLE001 - the control loop must go on: hold
                        return self._repeat(Status.HOLD, f"internal error: {type(exc).__name__}: {exc}")
        return self.step_reference(m)

    def step_reference(self, m: Measurement) -> Command:
        """:meth:`step` on the Python path alone (the reference of the compiled common cycle)."""
        reason = self._implausible(m)
        if reason:
            return self._repeat(Status.BAD_INPUT, reason)
        try:
            return self._cycle(m, float(m.t), False, False)
        except Exception as exc:          # noqa: BLE001 - the control loop must go on: hold
            return self._repeat(Status.HOLD, f"internal error: {type(exc).__name__}: {exc}")

    def _cycle(self, m: Measurement, t: float, fast: bool, estimated: bool, k: int = -1,
               phi: float = 0.0) -> Command:
        """The cycle after plausibility; ``fast``: the state rows were written by the compiled check (then
        the rest after the mover runs compiled too when it is the common case; ``k``, ``phi``: the cycle's
        sample and spindle read, as computed here otherwise); ``estimated``: that check also wrote the
        platform estimate (``state.T_world_top``, ``_T_pt``, the pose's position)."""
        st = self.state
        n = self._n
        if k < 0:
            k = min(max(round(t / self.dt), 0), n - 1)
            phi = float(m.phi)
        kn = k + 1 if k < n - 1 else n - 1
        st.t, st.k, st.k_next = t, k, kn
        if not fast:
            st.J_prev[:] = st.J
            st.q[:] = m.q
            st.J[:] = self._J_m               # _implausible's M q + c of these encoders
        st.phi = phi
        est = self.estimator
        fr = m.frame
        if fr is not None:
            try:
                T = np.asarray(fr.T, float)
                if T.shape == (4, 4):
                    est.feed(T, float(fr.stamp), k, getattr(fr, "cov", None))
            except (TypeError, ValueError, AttributeError):
                pass
        sf = m.serial_frame
        if sf is not None:
            try:
                T = np.asarray(sf.T, float)
                if T.shape == (4, 4):
                    est.feed_serial(T, float(sf.stamp), k, getattr(sf, "cov", None))
            except (TypeError, ValueError, AttributeError):
                pass
        if fast:
            # without ``estimated`` (a frame cycle) the same estimate compiled, after the frame; with it the
            # plausibility call wrote the estimate and its pose
            if self._uses_estimate and not estimated:
                self._fast[3](self._B, self._I, k)      # type: ignore[index]
        else:
            if self._uses_estimate:
                T_wt = est.estimate(k, self._T_wt)
                T_pt = np.dot(self.T_platform_world, T_wt, out=self._T_pt)
                st.pose[:3] = T_pt[:3, 3]
                st.pose[3:] = euler_zyx(T_pt[:3, :3])
                st.T_world_top[:] = T_wt
            else:
                st.pose[:] = self._safe_pose
            st.theta[:] = m.theta if m.theta is not None else self._safe_theta
            st.pose_cmd[:] = self._safe_pose
            st.offset_cmd[:] = self._safe_offset
            st.theta_cmd[:] = self._safe_theta
        pol = self.policy
        mover = self.mover
        if k >= n - 1:
            status, trigger, info = _FINISHED, "", None
            off = (mover.move_to(self._safe_offset) if not pol.tracking
                   else mover.track(self._safe_offset, self._zero6))
        else:
            out = pol.decide(st)
            trigger, info = out.trigger, out.info
            status = _OK
            tgt = out.target
            if out is self._out_prev:
                tl, vl, finite = self._out_lists
            else:
                tl, vl = tgt.tolist(), out.target_velocity.tolist()
                # all finite (as all_finite: a finite sum has finite terms, else each element is tested)
                finite = math.isfinite(sum(tl) + sum(vl)) or (all(map(math.isfinite, tl))
                                                              and all(map(math.isfinite, vl)))
                if self._repeats:
                    self._out_prev, self._out_lists = out, (tl, vl, finite)
            if not finite:
                status = _FALLBACK
                off = (mover.track(self._safe_offset, self._zero6) if pol.tracking
                       else mover.move_to(self._safe_offset))
            else:
                if not out.ok:
                    status = _FALLBACK    # the policy's own fallback (QP: its last rate, decaying)
                if pol.tracking:                # the mover takes the lists just made
                    acc = out.target_acceleration
                    off = mover.track_lists(tl, vl, None if acc is None else acc.tolist())
                else:
                    off = mover.move_to_list(tgt, tl)
        if fast:
            cmd = self._commit_fast(t, k, kn, off, status, trigger, info)
            if cmd is not None:
                return cmd
        return self._commit(m, t, k, kn, max(k - self._k_good, 1), off, status, trigger, info)

    def _commit_fast(self, t: float, k: int, kn: int, off: Array, status: Status, trigger: str,
                     info: dict | None) -> Command | None:
        """The cycle from the mover's offset ``off`` on, compiled (:func:`fast_cycle._post_kernel`): the
        command, or ``None`` if it is not the common case (then :meth:`_commit` runs it)."""
        if self._fast[1](off, k, self._PC, self._B, self._I):  # type: ignore[index]
            return None
        if not self._jfast:
            self.supervisor.accept_joints(self.supervisor.q)
        self._counts[status] += 1
        # Command(...) without its Python-level __new__ (all fields given)
        cmd = self.last = _tuple_new(Command, (t, kn, self._safe_pose.copy(), self._safe_theta.copy(),
                                               self._safe_T_rf.copy(), self._corr.copy(), status, trigger,
                                               info))
        return cmd

    def _commit(self, m: Measurement, t: float, k: int, kn: int, cycles: int, off: Array, status: Status,
                trigger: str, info: dict | None) -> Command:
        """The cycle from the mover's offset ``off`` on (the reference path): the platform command and its
        checks, the flange target and its checks, the commit, the command."""
        st = self.state
        mover = self.mover
        est = self.estimator
        plan_pose = self._plan_pose[kn]
        T_plan = self._T_plan[kn]
        pose = self._pose
        at_plan = not any(off.tolist())
        if at_plan:
            pose[:] = plan_pose
        else:
            self._alg.compose(plan_pose, off, pose, T_a=T_plan)
        # ---- supervisor, platform: range, tangency, crank rate (a too fast step is shortened once)
        sup = self.supervisor
        failed, theta = sup.check_platform_plan(kn, cycles) if at_plan else sup.check_platform(pose, cycles)
        if failed == "crank_rate":
            at_plan = False
            step = float(np.abs(self.cell.platform.ik(pose) - sup.theta).max())
            f = 0.95 * self._crate * cycles / step
            pose[:] = self._safe_pose + f * (pose - self._safe_pose)
            failed, theta = sup.check_platform(pose, cycles)
            if not failed:
                self._alg.relative(plan_pose, pose, self._off, T_a=T_plan)
                mover.reset(self._off)
        reason = ""
        prev_pose, prev_theta = self._safe_pose.copy(), self._safe_theta.copy()
        prev_off = self._safe_offset.copy()
        if failed:
            reason = f"platform: {failed}"
            sup.count(failed)
            status = Status.HOLD
            pose[:] = self._safe_pose
            theta = self._safe_theta.copy()
            at_plan = False
            self._alg.relative(plan_pose, pose, self._off, T_a=T_plan)
            mover.reset(self._off)
        assert theta is not None              # the supervisor's (passed) or the last safe one
        self._set_platform(k, kn, pose, theta, plan_pose, at_plan)
        # ---- the serial target for the platform just commanded
        T_rf = self._flange_target(k, kn)
        failed, q_cmd = sup.check_serial(T_rf, cycles)
        if failed:
            sup.count(failed)
            reason = f"serial: {failed}" + (f"; {reason}" if reason else "")
            status = Status.HOLD
            self._safe_pose[:], self._safe_theta[:], self._safe_offset[:] = prev_pose, prev_theta, prev_off
            sup.accept_platform(prev_pose, prev_theta)
            self._T_wt_cmd[:] = self.T_world_platform @ T_from_pose_into(prev_pose, self._T_top)
            est.push_command(k, self._T_wt_cmd)
            mover.reset(self._alg.relative(plan_pose, prev_pose, self._off, T_a=T_plan))
            T_rf = self._safe_T_rf
        else:
            assert q_cmd is not None
            sup.accept(q_cmd, self._safe_pose, self._safe_theta)
            self._safe_T_rf[:] = T_rf
        est.serial.push_command_product(k, T_rf, self._T_fr)
        self._t_good, self._k_good, self._since = t, k, 0
        self._q_good[:] = st.q
        self._J_good[:] = self._J_m           # _implausible's controller joints of these encoders
        self._phi_good = st.phi
        if m.theta is not None:
            self._theta_good[:] = m.theta
        info = {"reason": reason, **(info or {})} if reason else info
        return self._emit(status, kn, t, trigger, info, T_rf)

    def _set_platform(self, k: int, kn: int, pose: Array, theta: Array, plan_pose: Array,
                      at_plan: bool) -> None:
        self._safe_pose[:] = pose
        self._safe_theta[:] = theta
        if at_plan:                           # pose = plan.pose[kn]: its frames were computed once
            self._safe_offset[:] = self._off_plan[kn]
            self._T_wt_cmd[:] = self._T_wt_plan[kn]
        else:
            self._alg.relative(plan_pose, pose, self._safe_offset, T_b=self._T_top,  # _T_top = T(pose)
                               T_a=self._T_plan[kn])
            np.matmul(self.T_world_platform, self._T_top, out=self._T_wt_cmd)
        self.supervisor.accept_platform(pose, theta)
        self.estimator.push_command(k, self._T_wt_cmd)

    def _flange_target(self, k: int, kn: int) -> Array:
        """The flange target for sample ``kn``; when computed by the compiled path its correction (the
        command's ``pose_error``) is in ``self._corr_t`` and ``self._corr_for`` is the target."""
        st = self.state
        if self.policy.compensate:
            est = self.estimator
            phi = st.phi + (self._phi_step[k] if kn > k else 0.0)
            est.advance(k + 1)
            T_rf = self.comp.flange_target_model(kn, est.model(k + 1), est, phi, est.serial,
                                                 self.data.T_robot_flange[kn], self._corr_t)
            if T_rf is not None:
                self._corr_for = T_rf
                return T_rf
            T_wt = est.estimate(k + 1, self._T_wt)
            return self.comp.flange_target(kn, T_wt, phi, est.serial)
        return self.data.T_robot_flange[kn].copy()

    def _emit(self, status: Status, kn: int, t: float, trigger: str, info: dict | None,
              T_rf: Array) -> Command:
        if T_rf is self._corr_for:            # computed with the target by the compiled path
            self._corr[:] = self._corr_t
        else:
            pose_error_into(self.data.T_robot_flange[kn], T_rf, self._corr)
        self._corr_for = None
        self._counts[status] += 1
        cmd = Command(float(t), kn, self._safe_pose.copy(), self._safe_theta.copy(), T_rf.copy(),
                      self._corr.copy(),
                      status, trigger, info)
        self.last = cmd
        return cmd
