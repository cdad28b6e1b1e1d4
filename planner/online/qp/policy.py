"""The QP offset policy (:class:`QpOffsets`) and its settings; see :mod:`planner.online.qp`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from constraints.safe_set import POLICY
from kinematics.transforms import inv_T

from ..policy import CellState, PlanData, PolicyOutput
from ..scalar import ArmFactors, T_from_pose_into, rot_log
from .context import NX, QpContext
from .problem import build_qp
from .reference import avoidance_reference

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

    from ..compensation import ToolFrameEstimator
    from ..supervisor import SafetySupervisor

Array = np.ndarray

__all__ = ["QpOffsets", "QpOptions"]

_new_output = tuple.__new__     # a PolicyOutput from its six fields without the NamedTuple's Python __new__


@dataclass(frozen=True)
class QpOptions:
    """Weights, margins and solver settings of :class:`QpOffsets` (angles [rad], lengths [m]).

    Attributes:
        joint_margin: hard margin inside the serial box; reference_margin: the reference's soft clamp.
        wrist_margin: hard ``|J5| >= wrist_margin``; wrist_detour: radius the reference keeps.
        elbow_margin: hard margin of the elbow index; shoulder_margin: wrist centre from joint 1's axis.
        crank_margin: inside ±theta_limit; min_tangency: every leg's sqrt(D)/L at least this.
        braking_fraction: the fraction of the deceleration its hard rows allow that the crank range rows
            count on to stop a crank before its margin (:class:`planner.online.qp.CrankRangeLimit`;
            assumption, 0.5: the mover's jerk limit and the other rows leave the rest).
        slack_weight: the L1 price of a soft (margin) row's violation, per unit of the row (rad or m);
            exact (no margin given up while it can be kept) while the rows' multipliers stay below it; larger
            prices slow ADMM down (on the demo's second course 1: 0.25 % of cycles unsolved in 200 iterations,
            10:
            2.3 %, 100: 15 %; assumption, 1).
        track_gain: fraction of the joints' deviation from the reference corrected per cycle (the serial
            joints' target step is the reference's own step plus this fraction of the deviation; 1 would
            be dead-beat, which the loop's delays (servo lag, platform link) turn into an oscillation of
            the nearly-singular wrist).
        w_track, w_track_wrist: reference tracking weights (per rad^2); w_home: platform excursion;
        w_rate: platform rate; w_smooth: platform rate change (serial per rad^2; platform pose per its range,
        5 mm ~ 0.1 rad).
        max_iter, eps, eps_rel, rho, check_termination, time_limit [s]: OSQP settings (fixed; no adaptive
            rho, no polishing). ``eps`` is OSQP's ``eps_abs``, ``eps_rel`` its ``eps_rel``, both on the rates
            [rad/s, m/s] of the equilibrated problem: 1e-3 m/s is 8 um a cycle, against a relative-pose error
            p95 of ~50 um and a sensor noise floor of tens of um. Assumption (a tuning, measured; issue 13,
            benchmarks/RESULTS.md "Engineer A3"): against 1e-4 (before), on the captured QPs of Test Two,
            the crossing and Test One ADMM iterations p50 20 / 20 / 15 -> 15 / 15 / 15, p90 30 / 30 / 25 ->
            20 / 20 / 20, OSQP's update + solve 0.77-0.86x, the rates' largest change 1.9e-4 m/s (1.5 um a
            cycle); in the closed loop (those courses x calibrated / uncalibrated truth x seeds 0, 1) every
            run completed, relative error p95 0.0637 -> 0.0639 mm on average (worst 0.091 -> 0.093), max
            0.167 -> 0.152 mm, fallback cycles 13 -> 8, no supervisor hold either way; 2e-3 was as good (p95
            0.0637, 2 fallback cycles), either alone saved fewer (p50 20 / 20 / 15 with ``eps`` alone,
            20 / 15 / 15 with ``eps_rel`` alone). The solve budget is ``max_iter`` (deterministic: the same
            inputs give the same command); ``time_limit`` is a wall-clock guard only (1 s by default) — a
            tight one would make the output depend on the machine's load.
        accept_tol: a "solved inaccurate" solution (iteration or time budget) is used only if every row holds
            to this, in the rates [rad/s, m/s] (1e-3 m/s: 8 um a cycle; assumption: the 10 eps it was when
            eps was 1e-4, kept apart from the termination tolerances).
        scaling: Ruiz equilibration iterations (OSQP's algorithm,
            :func:`planner.online.qp.problem.ruiz_equilibration`),
            computed once at set-up on the first sample's problem and kept: OSQP redid them on every matrix
            update (~45 us a cycle); 10 (OSQP's default): fewer changed the closed-loop outcomes when OSQP
            redid them per cycle (2 and 4 mixed on the crossing, 1 failed Test Two uncalibrated;
            benchmarks/RESULTS.md). OSQP's ``eps`` then applies to the equilibrated problem.
    """

    joint_margin: float = POLICY.joint_margin          # margins: constraints.safe_set.POLICY (one safe set)
    reference_margin: float = math.radians(1.5)
    wrist_margin: float = POLICY.wrist_margin
    wrist_detour: float = math.radians(6.0)
    elbow_margin: float = POLICY.elbow_margin
    shoulder_margin: float = POLICY.shoulder_margin
    crank_margin: float = POLICY.crank_margin
    track_gain: float = 0.05
    w_track: float = 2000.0
    w_track_wrist: float = 4000.0
    w_home: float = 0.01
    w_rate: float = 2.0
    w_smooth: float = 2.0
    min_tangency: float = POLICY.min_tangency
    braking_fraction: float = 0.5
    slack_weight: float = 1.0
    max_iter: int = 200
    eps: float = 1e-3
    eps_rel: float = 1e-3
    accept_tol: float = 1e-3
    rho: float = 1.0
    check_termination: int = 5
    time_limit: float = 1.0
    scaling: int = 10


class QpOffsets:
    """The QP offset policy (see the module docstring). ``compensate`` is True."""

    name = "qp"
    compensate = True
    tracking = True
    uses_estimate = True

    def __init__(self, settings: QpOptions | None = None):
        self.settings = settings or QpOptions()
        self._serial: ToolFrameEstimator | None = None
        self._supervisor: SafetySupervisor | None = None
        self._X = np.zeros(36)                  # bind's scratch of the packed linearisation (LIN_SCRATCH)
        self._pose_cmd_prev = self._X[29:35]

    @property
    def _have_cmd_prev(self) -> bool:
        """Whether :attr:`_pose_cmd_prev` holds the pose commanded last cycle (the packed kernel's flag)."""
        return bool(self._X[35])

    @_have_cmd_prev.setter
    def _have_cmd_prev(self, v: bool) -> None:
        self._X[35] = 1.0 if v else 0.0

    def attach_serial_estimator(self, serial: ToolFrameEstimator | None) -> None:
        """Use ``serial`` (the corrector's serial tool frame estimator, robot base, tool = roller) in the
        linearisation: the roller frame is the model's with its applied bias, the frame the compensation
        pose's flange target puts on the plan (None: the model's)."""
        self._serial = serial
        self._set_bias_rate()

    def attach_supervisor(self, supervisor: SafetySupervisor | None) -> None:
        """Linearise the serial side at ``supervisor.q`` (the DH joints last commanded, the ones its rate
        check and the serial tool bias are relative to) instead of the encoders (None: the encoders). The
        encoders lag the command by the servo's lag (``(1 - g) v tau`` with a feed-forward gain ``g < 1``),
        which the serial bias has learnt already: at the encoders the QP counted that lag twice and corrected
        it with the platform (issue 13: p95 2.5 mm at ``g`` = 0.9 on the demo's third course)."""
        self._supervisor = supervisor

    def bind(self, cell: Cell, data: PlanData, dt: float) -> None:
        """Set up everything once: reference, kinematic constants, the QP and its solver."""
        import pinocchio as pin

        from ..moves import PlatformMover

        S = self.settings
        self.cell, self.data, self.dt = cell, data, dt
        robot = cell.robot
        self.robot = robot
        self.q_ref = avoidance_reference(robot, data.plan.q, S)
        from constraints.singularity import wrist_trigger  # lazy: constraints imports casadi

        self.s5 = np.where(wrist_trigger(robot, self.q_ref).value >= 0.0, 1.0, -1.0)     # side of J5
        # elbow branch interval from the plan's start
        self._arm = ArmFactors.from_robot(robot)
        a0 = math.remainder(float(data.plan.q[0, 2]) + self._arm.phase, 2 * math.pi)
        k = math.floor(a0 / math.pi)
        interval = (k * math.pi, (k + 1) * math.pi)
        w = np.full(6, S.w_track)
        w[3:] = S.w_track_wrist
        self.mover_box = PlatformMover(cell.platform, dt).box
        self.problem = build_qp(robot, cell.platform, dt, S, self.mover_box, interval, w)
        # kinematics
        self._pin = pin
        self._model = robot.pinocchio_model()
        self._fid = self._model.getFrameId("flange")
        fl = self._model.frames[self._fid]
        T_fr = np.asarray(cell.T_flange_roller, float)
        M_roller = fl.placement * pin.SE3(T_fr[:3, :3], T_fr[:3, 3])
        self._fid_roller = self._model.addFrame(pin.Frame("roller", fl.parentJoint, M_roller,
                                                          pin.FrameType.OP_FRAME))
        self._pdata = self._model.createData()
        self._LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self.T_pr = inv_T(cell.T_world_platform) @ cell.T_world_robot
        self.R_pr = self.T_pr[:3, :3].copy()
        self._R6 = np.zeros((6, 6))
        self._R6[:3, :3] = self.R_pr
        self._R6[3:, 3:] = self.R_pr
        self._T_pro = np.eye(4)
        self._T_roller = np.eye(4)
        self._T_a, self._T_b = np.eye(4), np.eye(4)
        self._R_pr_identity = bool(np.array_equal(self.R_pr, np.eye(3)))
        self.T_fr = np.asarray(cell.T_flange_roller, float)
        self.T_tm = np.asarray(cell.T_top_mandrel, float)
        self.T_mt = inv_T(self.T_tm)
        self.psi = data.plan.T_mandrel_roller
        self._T_tm_psi = np.ascontiguousarray(np.asarray(cell.T_top_mandrel, float) @ self.psi)
        self._q_ref_step = np.vstack([np.diff(self.q_ref, axis=0), np.zeros((1, 6))])
        self._s5_list = self.s5.tolist()
        self.phi_plan = data.plan.phi
        from constraints.cell_margins import CellMargins
        self._margins = CellMargins(cell, min_tangency=S.min_tangency)
        # the linearisation's scratch and state (kernel.LIN_SCRATCH) and the context: views of one array
        m = self._margins.size
        nX = 36 + 14 * m
        from .kernel import CTX_SIZE, OUT_SIZE, XW_TAIL

        XW = self._XW = np.zeros(nX + XW_TAIL)                  # kernel.DECIDE_SCRATCH
        self.ctx = QpContext.packed(XW[nX:nX + CTX_SIZE])
        self._S = XW[nX + CTX_SIZE:nX + CTX_SIZE + OUT_SIZE]
        self._src: Any = None                   # the based kernels' inputs and their owner (_inputs_owner)
        self._based = False                     # the last linearise read them from their owner
        self._pose_plan = data.plan.pose
        # T(plan.pose[k]) as the corrector computes it (PlanData): the target's offset in one compiled call
        self._T_plan = data.T_platform_top
        self._dp_plan = np.vstack([np.diff(data.plan.pose, axis=0), np.zeros((1, 6))])
        from ..scalar import PoseAlgebra
        self._alg = PoseAlgebra()
        # decide's output state, views of one array (decide_output_kernel's layout, kernel.OUT_LAYOUT)
        self._S[74] = 1.0 / dt
        self._S[75] = self.problem.dt
        self._off, self._vel_prev = self._S[12:18], self._S[30:36]
        self.ctx.dp_prev2 = self._S[36:42]
        self._S[42:58] = self._S[58:74] = np.eye(4).ravel()        # the kernel's T(b) and T(a)^-1 T(b)
        self._T_top = np.eye(4)
        self._Rz = np.eye(4)
        self._Theta_list = [math.inf] * 6
        self.ctx.relative_jacobian[:3, 6:9] = -np.eye(3)
        self.ctx.relative_jacobian[:, 9:] = 0.0
        self.ctx.relative_jacobian[5, 9] = -1.0
        self._J_flat = self.ctx.relative_jacobian.reshape(-1)         # a view (C-contiguous (6, 12))
        assert np.shares_memory(self._J_flat, self.ctx.relative_jacobian)
        # flat positions in Jr of the platform angle columns' state-dependent entries, in linearise's order
        self._blk_idx = np.array([NX * r + 9 + c for r, c in ((0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2),
                                                              (2, 1), (2, 2), (3, 1), (3, 2), (4, 1), (4, 2),
                                                              (5, 2))])
        self._dp, self._tgt, self._vel, self._acc = (self._S[i:i + 6] for i in (0, 6, 18, 24))
        self._inv_dt = 1.0 / dt
        self._zero6 = np.zeros(6)
        self._ic = self._margins.names.index("crank1_lower")
        self._it = self._margins.names.index("leg1_tangency")
        X = self._X = XW[:nX]
        self._x13, self._B, self._pose_cmd_prev = X[0:13], X[13:29].reshape(4, 4), X[29:35]
        self._B[:] = np.eye(4)
        self._mval, self._mgrad = X[36:36 + m], X[36 + m:].reshape(m, 13)
        self._mgrad[:] = self._margins.gradient_template()
        self._lin_m: Any = None
        self._lin_fill: tuple | None = None
        self._fused = False                     # the last linearise(fill=True) filled in its compiled call
        self._lin_args = self._kernel_constants()
        from . import kernel

        self._out_k = kernel.decide_kernel() if self._lin_args is not None else None
        st = CellState(data, q=data.plan.q[0].copy(), J=data.J[0].copy(), pose=data.plan.pose[0].copy(),
                       pose_cmd=data.plan.pose[0].copy(), theta=data.plan.theta[0].copy(),
                       phi=float(data.plan.phi[0]),
                       theta_cmd=data.plan.theta[0].copy())
        self.problem.setup(self.linearise(st))
        fa = self.problem.fill_arguments() if self._lin_m is not None else None
        # the serial estimator's advance, the linearisation and the fill in one compiled call
        # (kernel.decide_linearise_kernel), its constants in one array (kernel.DECIDE_CONSTANTS)
        self._lin_fill = None
        self._E0 = np.zeros(23)                 # the bias buffer without a serial estimator (no bias)
        if fa is not None and self._lin_args is not None:
            C, PT = self._lin_args[1], self._lin_args[2]
            K = np.concatenate([C, np.zeros(6), fa[0], np.hstack([PT, self.s5[:, None]]).ravel()])
            fns = kernel.decide_linearise()
            self._lin_fill = (fns[0], K, fa[1], fa[2], fns[1])
            self._set_bias_rate()
        # OSQP's solve, then the unscaling and the output in one compiled call (kernel.solve_output_kernel)
        Z = self.problem.compiled_solution()
        fo = kernel.solve_output() if self._out_k is not None and self._T_plan is not None else None
        self._post: tuple | None = None
        if Z is not None and fo is not None and self.problem._sol_k is not None:
            self._post = (fo[0], Z, np.zeros(self.problem.nx), fo[1])
        self.reset(None)

    def _set_bias_rate(self) -> None:
        """The serial estimator's bias rate into the compiled linearisation's constants (zeros: none)."""
        lf = getattr(self, "_lin_fill", None)
        if lf is not None:
            ser = self._serial
            lf[1][299:305] = 0.0 if ser is None else ser._rate_a

    def reset(self, state: CellState | None) -> None:
        """Zero warm start and rates."""
        self.ctx.dp_prev[:] = 0.0
        self.ctx.dp_prev2[:] = 0.0
        self._have_cmd_prev = False
        self._vel_prev[:] = 0.0
        self._Theta_list = [math.inf] * 6
        self.problem.warm_start_zero()
        self.last_info: dict[str, Any] = {}

    def _kernel_constants(self) -> tuple | None:
        """The constants of :func:`planner.online.qp.kernel.linearise_kernel` (None: numba missing, the
        reference is used): the pinocchio model's joint placements and roller frame, the plan's arrays."""
        from . import kernel

        if not kernel.numba_available():
            return None
        model = self._model
        PL = np.ascontiguousarray([model.jointPlacements[i + 1].homogeneous for i in range(6)], dtype=float)
        if model.njoints != 7 or any(model.joints[i + 1].shortname() != "JointModelRZ" for i in range(6)):
            return None
        M_tool = np.ascontiguousarray(model.frames[self._fid_roller].placement.homogeneous, dtype=float)
        a = self._arm
        arm = np.array([a.a1, a.a2, a.a3, a.w, a.off2, a.off3], float)
        c = np.ascontiguousarray
        self._I4 = np.eye(4)
        self._applied, self._has_bias = [0.0] * 6, False
        cm = self._margins
        # CellMargins' compiled rows without the Margin around them (its evaluate() is the fallback)
        self._cm_into = cm.backend == "numba"
        # then the last step, the rows and the linearisation in one compiled call, its constants packed
        packed = kernel.pack_margins(cm.kernel_constants())
        self._lin_m = kernel.linearise_packed() if self._cm_into and packed is not None else None
        C = np.concatenate([PL.ravel(), M_tool.ravel(), np.asarray(self.T_pr, float).ravel(), arm,
                            [float(self.settings.track_gain), float(self._ic), float(self._it)],
                            packed if packed is not None else []])
        n = len(self.q_ref)
        PT = np.hstack([np.asarray(self._T_tm_psi, float).reshape(n, 16),
                        np.asarray(self.phi_plan, float).reshape(n, 1), self.q_ref, self._q_ref_step,
                        np.asarray(self._pose_plan, float), self._dp_plan])
        return kernel.kernels()[0], c(C), c(PT)

    # ------------------------------------------------------------------ linearisation
    def linearise(self, state: CellState, fill: bool = False) -> QpContext:
        """Fill :attr:`ctx` at the measured state (see the module docstring). The relative-pose rows are in
        the platform base's axes (``e`` likewise), which needs no rotation of the Jacobian blocks. The
        compiled kernel (:mod:`planner.online.qp.kernel`) when numba is installed, else
        :meth:`linearise_reference` (tested equal). ``fill``: then also the problem's ``q, l, u, Ax``
        (:meth:`QpProblem.fill`; in the same compiled call when there is one), ready for ``push(True)``."""
        args = self._lin_args
        if args is None:
            self.linearise_reference(state)
            self._fused = self._based = False
            if fill:
                self.problem.fill(self.ctx)
            return self.ctx
        fn, C, PT = args
        ctx = self.ctx
        # the joints linearised at: the supervisor's (the ones commanded last) if one is attached, as in
        # linearise_reference
        sup = self._supervisor
        if sup is None:
            q = state.q
            ctx.controller_joints = state.J
        else:
            q = sup.q
            ctx.controller_joints = sup.J
        ctx.joints = q
        ctx.pose_estimate = state.pose
        ctx.pose_cmd = state.pose_cmd
        ctx.crank_angles_cmd = state.theta_cmd
        kn = state.k_next
        ctx.k_next = kn
        ser = self._serial
        W: Array = ctx.buffer  # type: ignore[assignment]  # bind's context is packed
        lf = self._lin_fill if fill else None
        if lf is not None:
            # the serial estimator's advance, then as below, and the problem's fill (QpProblem.fill's
            # compiled kernel), in one call
            E = self._E0 if ser is None else ser._E
            src = self._src
            if src is None or not (src[0] is q and src[1] is ctx.controller_joints and src[2] is state.pose
                                   and src[3] is state.pose_cmd and src[4] is state.theta_cmd and src[5] is E
                                   and src[6] is state.offset_cmd):
                src = self._src = self._inputs_owner(q, ctx.controller_joints, state.pose, state.pose_cmd,
                                                     state.theta_cmd, E, state.offset_cmd)
            self._based = src[7] is not None
            if self._based:
                lf[4](src[7], float(state.phi), state.k, kn, lf[1], lf[2], self._XW, lf[3])
            else:
                lf[0](q, state.pose, state.pose_cmd, ctx.controller_joints, state.theta_cmd, E,
                      float(state.phi), state.k, kn, lf[1], lf[2], self._XW, lf[3])
            ctx.shoulder_distance = float(W[84])
            ctx.wrist_side = self._s5_list[kn]
            self._fused = True
            return ctx
        if ser is not None:
            ser.advance(kn)
            a = ser.applied.tolist()
            if a != self._applied:
                # [R_b, b]: the bias as applied to a frame (recomputed only when the applied bias moved)
                ser.apply_bias(self._I4, self._B)
                self._applied = a
                self._has_bias = any(a)
        elif self._has_bias:
            self._has_bias, self._applied = False, [0.0] * 6
        self._fused = self._based = False
        fm = self._lin_m
        if fm is not None:
            # the step commanded last cycle (as below), the margins and the linearisation: one call
            fm(q, state.pose, state.pose_cmd, float(state.phi), state.k, kn, self._has_bias, C, PT, self._X,
               W)
            ctx.shoulder_distance = float(W[84])
            ctx.wrist_side = self._s5_list[kn]
            if fill:
                self.problem.fill(ctx)
            return ctx
        if self._have_cmd_prev:
            # the step really commanded last cycle (the mover's, not the QP's dp), as in linearise_reference
            np.subtract(state.pose_cmd, self._pose_cmd_prev, out=ctx.dp_prev)
        self._pose_cmd_prev[:] = state.pose_cmd
        self._have_cmd_prev = True
        x13 = self._x13
        mval, mgrad = self._mval, self._mgrad
        x13[6:12] = state.pose_cmd
        cm = self._margins
        if self._cm_into:
            # its crank and tangency rows are written whole each call; 0 or 1 + the leg out of reach
            m_ok = math.isfinite(sum(state.pose_cmd.tolist())) and cm.evaluate_into(x13, mval, mgrad) == 0
        else:
            try:
                mg = cm.evaluate(x13)
                mval[:], mgrad[:] = mg.value, mg.gradient
                m_ok = True
            except Exception:  # noqa: BLE001 - a pose out of reach: keep the last crank/tangency rows
                m_ok = False
        fn(q, state.pose, float(state.phi), state.k, kn, self._B, self._has_bias, C, PT, mval, mgrad, m_ok, W)
        ctx.shoulder_distance = float(W[84])
        ctx.wrist_side = self._s5_list[kn]
        if fill:
            self.problem.fill(ctx)
        return ctx

    def _inputs_owner(self, *arrays: Array) -> tuple:
        """``(*arrays, owner)``: ``owner`` the one float64 array (the corrector's buffer) that the compiled
        linearisation's and output's inputs (``q, J, pose, pose_cmd, theta_cmd`` (6,), the serial bias buffer
        (23,), ``offset_cmd`` (6,)) are contiguous views of, their offsets in it written to the scratch's tail
        (kernel.DECIDE_SCRATCH); None if they are not all views of one."""
        base = getattr(arrays[0], "base", None)
        if (type(base) is not np.ndarray or base.dtype != np.float64 or base.ndim != 1
                or not base.flags.c_contiguous):
            return (*arrays, None)
        p0 = base.__array_interface__["data"][0]
        offs = []
        for a, n in zip(arrays, (6, 6, 6, 6, 6, 23, 6)):
            if (type(a) is not np.ndarray or a.base is not base or a.dtype != np.float64 or a.shape != (n,)
                    or a.strides != (8,)):
                return (*arrays, None)
            d = a.__array_interface__["data"][0] - p0
            if d < 0 or d % 8 or d // 8 + n > base.size:
                return (*arrays, None)
            offs.append(d // 8)
        self._XW[-7:] = offs
        return (*arrays, base)

    def linearise_reference(self, state: CellState) -> QpContext:
        """:meth:`linearise` by pinocchio, numpy and :class:`constraints.cell_margins.CellMargins` (the
        definition; the kernel is tested equal to it)."""
        pin = self._pin
        ctx = self.ctx
        sup = self._supervisor
        if sup is None:
            q = state.q
            ctx.controller_joints = state.J
        else:
            q = sup.q                                   # the joints commanded last (see attach_supervisor)
            ctx.controller_joints = sup.J
        ctx.joints = q
        ctx.pose_estimate = state.pose
        ctx.pose_cmd = state.pose_cmd
        if self._have_cmd_prev:
            # the step really commanded last cycle (the mover's, not the QP's own dp: its jerk limit lags it)
            np.subtract(state.pose_cmd, self._pose_cmd_prev, out=ctx.dp_prev)
        self._pose_cmd_prev[:] = state.pose_cmd
        self._have_cmd_prev = True
        ctx.crank_angles_cmd = state.theta_cmd                # crank rows at the commanded pose
        kn = state.k_next
        ctx.k_next = kn
        ctx.pose_plan[:] = self._pose_plan[kn]
        ctx.dp_plan[:] = self._dp_plan[state.k]
        ctx.dp_plan_prev[:] = self._dp_plan[state.k - 1] if state.k > 0 else 0.0
        Jr = ctx.relative_jacobian
        # serial columns: the roller frame's Jacobian (robot base axes) in the platform base
        fid = self._fid_roller
        pin.computeJointJacobians(self._model, self._pdata, q)
        pin.updateFramePlacements(self._model, self._pdata)
        J6 = pin.getFrameJacobian(self._model, self._pdata, fid, self._LWA)
        if self._R_pr_identity:
            Jr[:, :6] = J6
        else:
            np.matmul(self._R6, J6, out=Jr[:, :6])
        T_roller = self._pdata.oMf[fid].homogeneous
        ser = self._serial
        if ser is not None:
            # the real roller: the serial tool's learnt bias (robot base) on the model's, as the compensation
            # pose removes it from the flange target (the same applied bias: cycle k_next). The Jacobian stays
            # the model's (the bias rotation, ~1 mrad, turns it by as much)
            ser.advance(kn)
            if ser.applied.any():
                T_roller = ser.apply_bias(T_roller, self._T_roller)
        T_pro = np.matmul(self.T_pr, T_roller, out=self._T_pro)
        # shoulder index: |shoulder factor| (wrist centre distance from joint 1's axis) and its gradient,
        # the scalar twin of constraints.singularity.singularity_factors / factor_gradients
        q2, q3 = q.tolist()[1:3]
        ctx.shoulder_distance = self._arm.shoulder_into(q2, q3, ctx.shoulder_gradient)
        # platform columns: -I for the position, [skew(r_top) E; -E] for the Euler angles
        pose = state.pose
        T_top = T_from_pose_into(pose, self._T_top)
        x0, y0, z0, a, b = pose.tolist()[:5]
        (_, _, _, px), (_, _, _, py), (_, _, _, pz), _ = T_pro.tolist()
        r0, r1, r2 = px - x0, py - y0, pz - z0
        ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
        # E columns: c0 = (0, 0, 1), c1 = (-sa, ca, 0), c2 = (ca cb, sa cb, -sb)
        e20, e21, e22 = ca * cb, sa * cb, -sb
        # the entries of Jr[:, 9:] that change (its zeros never do), in one write
        self._J_flat[self._blk_idx] = (r1, -r2 * ca, r1 * e22 - r2 * e21, -r0, -r2 * sa, r2 * e20 - r0 * e22,
                                       r0 * ca + r1 * sa, r0 * e21 - r1 * e20, sa, -e20, -ca, -e21, -e22)
        # relative pose error to psi(k+1) in platform-base axes, minus the spindle's planned step
        c, s = math.cos(state.phi), math.sin(state.phi)
        Rz = self._Rz
        Rz[0, 0] = c
        Rz[0, 1] = -s
        Rz[1, 0] = s
        Rz[1, 1] = c
        T_tgt = np.matmul(T_top, np.matmul(Rz, self._T_tm_psi[kn], out=self._T_a), out=self._T_b)
        tt = T_tgt.tolist()
        w0, w1, w2 = rot_log(T_tgt[:3, :3] @ T_pro[:3, :3].T)
        e0, e1, e2 = tt[0][3] - px, tt[1][3] - py, tt[2][3] - pz
        dphi = float(self.phi_plan[kn]) - state.phi
        if dphi != 0.0:
            (_, _, zx, ox), (_, _, zy, oy), (_, _, zz, oz), _ = T_top.tolist()
            tx, ty, tz = px - ox, py - oy, pz - oz
            # the roller moves relative to the mandrel by -(z x r_top, z) per unit spindle angle
            e0 += (zy * tz - zz * ty) * dphi
            e1 += (zz * tx - zx * tz) * dphi
            e2 += (zx * ty - zy * tx) * dphi
            w0 += zx * dphi
            w1 += zy * dphi
            w2 += zz * dphi
        ctx.relative_error[:] = (e0, e1, e2, w0, w1, w2)
        # crank Jacobian and leg tangencies at the commanded pose (one compiled call,
        # constraints.cell_margins)
        x13 = self._x13
        x13[6:12] = state.pose_cmd
        try:
            mg = self._margins.evaluate(x13)
        except Exception:  # noqa: BLE001 - a pose out of reach: keep the last linearisation
            mg = None
        if mg is not None:
            ic, it = self._ic, self._it
            ctx.crank_jacobian[:] = mg.gradient[ic:ic + 12:2, 6:12]
            ctx.leg_tangency[:] = mg.value[it:it + 6]
            ctx.leg_tangency_gradient[:] = mg.gradient[it:it + 6, 6:12]
        k = state.k
        dq = np.subtract(self.q_ref[k], q, out=ctx.dq_ref)
        dq *= self.settings.track_gain
        dq += self._q_ref_step[k]
        ctx.wrist_side = self._s5_list[kn]
        return ctx

    # ------------------------------------------------------------------ the cycle
    def decide(self, state: CellState) -> PolicyOutput:
        """Linearise, then the equality-constrained optimum if it holds every row
        (:meth:`QpProblem.interior`), else OSQP's update and solve; the target is the commanded pose plus
        ``dp``. Never raises: a failed linearisation or solve is reported with ``ok=False`` (and the last
        rate, decaying)."""
        ctx = self.ctx
        prob = self.problem
        post = self._post
        try:
            self.linearise(state, True)         # the fill included
            # no inequality row active at the equality-constrained optimum (most cycles): it is the
            # QP's exact optimum, and OSQP is not called
            interior = prob.interior(self._fused)
            if not interior:
                prob.push(self._fused)
            if post is None:
                ok, info = prob.interior_result() if interior else prob.solve()
            else:
                fn, Z, zx, fn_based = post
                sv, xs, sinfo = (1, prob.xi, prob.interior_info.copy()) if interior else prob.solve_status()
                if sinfo is not None and (xs is not None or sv != 1):
                    info = sinfo
                    # solved, or not usable: QpProblem.result's unscaling and the output below, compiled
                    if xs is None:
                        xs = zx
                    if self._based:         # pose_cmd, offset_cmd read from their owner
                        ok, mx = fn_based(xs, sv == 1, Z, self._src[7], self._T_plan, state.k_next, self._XW)
                    else:
                        ok, mx = fn(xs, sv == 1, Z, state.pose_cmd, state.offset_cmd, self._T_plan,
                                    state.k_next, self._XW)
                    self.last_info = info
                    return _new_output(PolicyOutput, (self._off, self._vel, "qp" if mx > 1e-9 else "", ok,
                                                      info, self._acc))
                ok, info = prob.result()    # solved inaccurate: its rows are checked
        except Exception as exc:          # noqa: BLE001 - the control loop must go on
            ok, info = False, {"status": f"error: {type(exc).__name__}", "iter": 0, "run_time": 0.0}
        self.last_info = info
        dp, acc, tgt, vel = self._dp, self._acc, self._tgt, self._vel
        kn = state.k_next
        T_plan = self._T_plan
        if self._out_k is not None and T_plan is not None:
            # the same arithmetic as below, in one compiled call (tested equal)
            mx = self._out_k(prob.x, ok, state.pose_cmd, state.offset_cmd, T_plan[kn], ctx.dp_prev, self._S)
            return PolicyOutput(self._off, vel, "qp" if mx > 1e-9 else "", ok, info, acc)
        if not ok:
            # keep the last rate, decaying (the mover and the corrector's crank check keep it safe)
            np.multiply(ctx.dp_prev, 0.9, out=dp)
        else:
            dp[:] = prob.x[6:]
        ctx.dp_prev2[:] = ctx.dp_prev
        ctx.dp_prev[:] = dp                # replaced by the step really commanded at the next linearisation
        # the target as an offset of the plan's pose of the next sample, its rate from the last offset
        np.add(state.pose_cmd, dp, out=tgt)
        off = self._alg.relative(self._pose_plan[kn], tgt, self._off,
                                 T_a=None if T_plan is None else T_plan[kn])
        np.subtract(off, state.offset_cmd, out=vel)
        vel *= self._inv_dt
        np.subtract(vel, self._vel_prev, out=acc)
        acc *= self._inv_dt
        self._vel_prev[:] = vel
        return PolicyOutput(off, vel, "qp" if np.abs(off).max() > 1e-9 else "", ok, info, acc)
