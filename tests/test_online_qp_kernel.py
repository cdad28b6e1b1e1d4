"""planner.online.qp.kernel: the compiled linearisation and fill equal their reference definitions
(`QpOffsets.linearise_reference`: pinocchio + CellMargins; `QpProblem.fill_reference`: the task and limit
classes), so a change of a row's meaning there fails here."""

import numpy as np
import pytest

from planner.online import OnlineCorrector, QpOffsets
from planner.online.policy import CellState
from planner.online.qp import build_qp
from planner.online.qp.kernel import numba_available
from planner.scenarios import WRIST_DIP, default_course_plan

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba is not installed")

FIELDS = ("relative_jacobian", "relative_error", "shoulder_gradient", "shoulder_distance", "crank_jacobian",
          "leg_tangency", "leg_tangency_gradient", "dq_ref", "pose_plan", "dp_plan", "dp_plan_prev",
          "wrist_side", "k_next")


@pytest.fixture(scope="module")
def dip(cell):
    plan = default_course_plan(WRIST_DIP)
    pol = QpOffsets()
    corr = OnlineCorrector(cell, plan, pol)
    return plan, pol, corr


def _state(cell, corr, rng, k, near_plan=True):
    plan = corr.plan
    q = plan.q[k] + rng.normal(scale=0.02 if near_plan else 0.3, size=6)
    pose = cell.pose_home + np.r_[rng.uniform(-0.005, 0.005, 3), rng.uniform(-0.03, 0.03, 3)]
    pose_cmd = pose + np.r_[rng.normal(scale=5e-4, size=3), rng.normal(scale=5e-3, size=3)]
    J = cell.robot.controller_from_dh(q)
    return CellState(corr.data, t=k * 0.008, k=k, k_next=k + 1, q=q, J=J, J_prev=J.copy(),
                     phi=float(rng.uniform(-0.3, 0.3)), pose=pose, pose_cmd=pose_cmd,
                     theta=cell.platform.ik(pose), theta_cmd=cell.platform.ik(pose_cmd))


def _snapshot(ctx):
    return {f: np.array(getattr(ctx, f), float) for f in FIELDS}


def _compare(pol, st, tol=1e-12, scramble=True):
    ctx = pol.ctx
    pol.linearise_reference(st)
    ref = _snapshot(ctx)
    # scramble the outputs: the kernel must write every one of them
    for f in FIELDS[:-2] if scramble else ():
        a = getattr(ctx, f)
        if isinstance(a, np.ndarray):
            a[...] = np.nan
    pol.linearise(st)
    got = _snapshot(ctx)
    for f in FIELDS:
        np.testing.assert_allclose(got[f], ref[f], rtol=0, atol=tol, err_msg=f)


def test_linearise_kernel_equals_the_reference(cell, dip):
    plan, pol, corr = dip
    assert pol._lin_args is not None                     # the compiled path is the one in use
    rng = np.random.default_rng(3)
    for k in list(range(0, plan.n - 1, 97)) + [plan.n - 2]:
        pol.ctx.dp_prev[:] = rng.normal(scale=1e-4, size=6)
        _compare(pol, _state(cell, corr, rng, k, near_plan=k % 2 == 0))


@pytest.mark.parametrize("bias", [np.r_[1.5e-3, -0.7e-3, 0.9e-3, 0.0, 0.0, 0.0],
                                  np.r_[1.5e-3, -0.7e-3, 0.9e-3, 1e-3, -2e-3, 0.5e-3]])
def test_linearise_kernel_applies_the_serial_bias_as_the_reference(cell, bias):
    """The serial tool's applied bias (translation only, and with a rotation) enters the roller frame the
    same way in both; the relative error moves by about the bias."""
    plan = default_course_plan(WRIST_DIP)
    pol = QpOffsets()
    corr = OnlineCorrector(cell, plan, pol)
    rng = np.random.default_rng(11)
    st = _state(cell, corr, rng, 400)
    pol.linearise(st)
    e0 = pol.ctx.relative_error.copy()
    ser = corr.estimator.serial
    ser.bias[:] = bias
    ser.advance(10**6)                                    # the applied bias reaches the learnt one
    np.testing.assert_array_equal(ser.applied, bias)
    _compare(pol, st)
    de = pol.ctx.relative_error[:3] - e0[:3]
    assert 0.3 * np.linalg.norm(bias[:3]) < np.linalg.norm(de) < 3 * np.linalg.norm(bias[:3]) + 1e-3


def test_unreachable_commanded_pose_keeps_the_last_crank_rows_like_the_reference(cell, dip):
    plan, pol, corr = dip
    rng = np.random.default_rng(4)
    st = _state(cell, corr, rng, 300)
    far = _state(cell, corr, np.random.default_rng(4), 300)
    far.pose_cmd = st.pose_cmd + np.r_[0.0, 0.0, 0.5, 0.0, 0.0, 0.0]
    with pytest.raises(Exception, match="out of reach"):
        pol._margins.evaluate(np.r_[np.zeros(6), far.pose_cmd, 0.0])
    pol.linearise(st)
    _compare(pol, far, scramble=False)
    pol.linearise(st)
    kept = pol.ctx.crank_jacobian.copy()
    pol.linearise(far)
    np.testing.assert_array_equal(pol.ctx.crank_jacobian, kept)


def test_margins_fused_into_the_linearisation_equal_the_separate_calls(cell, dip):
    """The linearisation with CellMargins' rows in the same compiled call writes the context bitwise as the
    separate CellMargins call and kernel do: reachable, out of reach (rows kept), non-finite."""
    plan, _pol, corr = dip
    pol, sep = QpOffsets(), QpOffsets()
    for p in (pol, sep):
        OnlineCorrector(cell, plan, p)
    sep._lin_m = None
    assert pol._lin_m is not None
    rng = np.random.default_rng(7)
    for k in (120, 300, 301, 302):
        st = _state(cell, corr, rng, k)
        if k == 301:
            st.pose_cmd = st.pose_cmd + np.r_[0.0, 0.0, 0.5, 0.0, 0.0, 0.0]      # a leg out of reach
        if k == 302:
            st.pose_cmd = st.pose_cmd.copy()
            st.pose_cmd[4] = np.nan
        for p in (pol, sep):
            p.linearise(st)
        np.testing.assert_array_equal(pol.ctx.buffer, sep.ctx.buffer)
        assert pol.ctx.shoulder_distance == sep.ctx.shoulder_distance


def test_fill_kernel_equals_the_limit_and_task_classes(cell, dip):
    """q, l, u, Ax and the slacks' sides of the kernel are those of the classes' linear/values/bounds, for
    both wrist sides, crank rates whose rate and acceleration bounds do not intersect, and rows beyond
    either bound."""
    plan, pol, corr = dip
    prob = pol.problem
    assert prob._kernel is not None
    rng = np.random.default_rng(7)
    ctx = pol.ctx
    for i, k in enumerate(range(5, plan.n - 2, 61)):
        pol.linearise(_state(cell, corr, rng, k, near_plan=i % 3 != 0))
        ctx.dp_prev[:] = rng.normal(scale=3e-4 if i % 4 else 3e-2, size=6)
        ctx.dp_plan_prev[:] = rng.normal(scale=1e-4, size=6)
        ctx.wrist_side = 1.0 if i % 2 else -1.0
        ctx.leg_tangency[:] = rng.normal(scale=0.05, size=6)
        ctx.shoulder_distance = float(rng.uniform(0.0, 0.3))
        prob.fill_reference(ctx)
        ref = [a.copy() for a in (prob.qv, prob.l, prob.u, prob._Ax, prob.sigma)]
        for a in (prob.qv, prob._lu, prob.sigma):
            a[:] = np.nan
        _fn, (_V, _S, dyn, sig, _soft) = prob._kernel
        prob._Ax[dyn] = np.nan                  # the state-dependent entries and the slacks' sides
        prob._Ax[sig] = np.nan
        prob.fill(ctx)
        for name, got, want in zip(("q", "l", "u", "Ax", "sigma"), (prob.qv, prob.l, prob.u, prob._Ax,
                                                                      prob.sigma), ref):
            np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15, err_msg=name)
        assert set(np.unique(prob.sigma)) <= {-1.0, 1.0}


def test_other_rows_use_the_reference_fill(cell, dip):
    """A problem whose limits are not build_qp's (here: no tangency rows) is filled by the classes."""
    plan, pol, corr = dip
    P = pol.problem
    limits = [lim for lim in P.limits if lim.name != "tangency"]
    from planner.online.qp import QpProblem

    other = QpProblem(P.tasks, limits, pol.settings, pol.dt)
    assert other._kernel is None
    full = build_qp(cell.robot, cell.platform, pol.dt, pol.settings, pol.mover_box, (0.0, np.pi),
                    np.full(6, 1.0))
    assert full._kernel is not None


def test_fill_of_a_context_of_separate_arrays_equals_the_packed_one(cell, dip):
    """The compiled fill reads a context whose arrays are not views of one buffer (copied into the layout)
    exactly as the policy's packed context."""
    from planner.online.qp import QpContext

    plan, pol, corr = dip
    prob = pol.problem
    rng = np.random.default_rng(11)
    for k in (40, 400, 900):
        ctx = pol.linearise(_state(cell, corr, rng, k))
        ctx.dp_prev[:] = rng.normal(scale=3e-4, size=6)
        prob.fill(ctx)
        want = [a.copy() for a in (prob.qv, prob._lu, prob._Ax, prob._qs, prob._lus, prob._Axs)]
        names = ("joints", "controller_joints", "pose_cmd", "crank_angles_cmd", "relative_error",
                 "relative_jacobian", "shoulder_gradient", "crank_jacobian", "dq_ref", "dp_prev",
                 "leg_tangency", "leg_tangency_gradient", "pose_plan", "dp_plan", "dp_plan_prev")
        loose = QpContext(**{f: np.array(getattr(ctx, f)) for f in names},
                          shoulder_distance=ctx.shoulder_distance, wrist_side=ctx.wrist_side)
        assert loose.buffer is None
        prob.fill(loose)
        for got, w in zip((prob.qv, prob._lu, prob._Ax, prob._qs, prob._lus, prob._Axs), want):
            np.testing.assert_array_equal(got, w)


def test_compiled_output_equals_numpy(cell):
    """decide's compiled output step (the step, the rates' history, the target's offset and rates) and the
    solution's compiled unscaling are the numpy path's, bitwise, solved or not."""
    plan = default_course_plan(WRIST_DIP)
    pols = [QpOffsets(), QpOffsets()]
    corrs = [OnlineCorrector(cell, plan, p) for p in pols]
    pols[1]._out_k = None
    pols[1].problem._sol_k = None
    pols[1]._post = None
    assert pols[0]._post is not None                  # the solution and the output in one compiled call
    rng = np.random.default_rng(3)
    seen = set()
    for k in range(100, 400, 37):
        st = _state(cell, corrs[0], rng, k, near_plan=False)
        if k != 322:                         # on the plan, a little off: solved
            st.q[:] = plan.q[k] + rng.normal(scale=1e-4, size=6)
            st.J[:] = cell.robot.controller_from_dh(st.q)
            for a in (st.pose, st.pose_cmd):
                a[:] = plan.pose[k] + rng.normal(scale=1e-5, size=6)
            st.theta_cmd[:] = cell.platform.ik(st.pose_cmd)
            st.phi = float(plan.phi[k])
        st.offset_cmd[:] = rng.normal(scale=1e-3, size=6)
        outs = [p.decide(st) for p in pols]
        seen.add(outs[0].ok)
        for a, b in zip(outs[0], outs[1]):
            if isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b)
            elif isinstance(a, dict):
                assert (a["status"], a["iter"]) == (b["status"], b["iter"])     # run_time is the clock's
            else:
                assert a == b
        np.testing.assert_array_equal(pols[0].ctx.dp_prev2, pols[1].ctx.dp_prev2)
        for name in ("x", "slack", "_xr"):
            np.testing.assert_array_equal(getattr(pols[0].problem, name), getattr(pols[1].problem, name))
    assert seen == {True, False}


def test_packed_margin_constants_unpack_to_the_cell_margins_tuple(cell):
    """The linearisation's one-array copy of CellMargins' kernel constants unpacks (compiled) to the same
    values and shapes, in the same order, and another tuple's shapes are refused (the unpacked call is then
    used)."""
    from constraints.cell_margins import CellMargins
    from planner.online.qp import kernel

    margs = CellMargins(cell, min_tangency=0.2).kernel_constants()
    packed = kernel.pack_margins(margs)
    assert packed is not None and packed.size == kernel.MARGINS_SIZE
    kernel.linearise_packed()
    got = kernel._mviews(packed)
    assert len(got) == len(margs)
    for g, a in zip(got, margs):
        assert np.shape(g) == np.shape(a)
        np.testing.assert_array_equal(g, a)
    assert kernel.pack_margins(margs[:-1]) is None
    assert kernel.pack_margins((np.zeros(5),) + margs[1:]) is None


def test_the_packed_linearisation_keeps_the_last_commanded_step(cell, dip):
    """dp_prev is the difference of the commanded poses of consecutive calls (none before the first call
    after a reset), as the unpacked path computes it."""
    plan, _pol, corr = dip
    pol, sep = QpOffsets(), QpOffsets()
    for p in (pol, sep):
        OnlineCorrector(cell, plan, p)
    sep._lin_m = None
    rng = np.random.default_rng(5)
    for p in (pol, sep):
        p.ctx.dp_prev[:] = 7.0
    sts = [_state(cell, corr, rng, k) for k in (200, 201, 202)]
    for i, st in enumerate(sts):
        for p in (pol, sep):
            p.linearise(st)
        np.testing.assert_array_equal(pol.ctx.buffer, sep.ctx.buffer)
        expect = np.full(6, 7.0) if i == 0 else sts[i].pose_cmd - sts[i - 1].pose_cmd
        np.testing.assert_array_equal(pol.ctx.dp_prev, expect)


def test_the_fused_linearisation_and_fill_equal_the_separate_calls(cell, dip):
    """linearise(fill=True) in one compiled call writes the context and the problem's q, [l; u], Ax, the
    slacks' sides and their equilibrated copies bitwise as linearise() then QpProblem.fill() do."""
    plan, _pol, corr = dip
    pol, sep = QpOffsets(), QpOffsets()
    for p in (pol, sep):
        OnlineCorrector(cell, plan, p)
    assert pol._lin_fill is not None
    sep._lin_fill = None
    rng = np.random.default_rng(9)
    for k in (50, 51, 300, 301):
        st = _state(cell, corr, rng, k, near_plan=k % 2 == 0)
        for p in (pol, sep):
            p.linearise(st, fill=True)
        assert pol._fused and not sep._fused
        np.testing.assert_array_equal(pol.ctx.buffer, sep.ctx.buffer)
        np.testing.assert_array_equal(pol.problem._buf, sep.problem._buf)
        for name in ("qv", "l", "u", "sigma", "_qs", "_lus", "_Axs"):
            assert np.shares_memory(getattr(pol.problem, name), pol.problem._buf), name
        np.testing.assert_array_equal(pol.problem.A.data, pol.problem._Ax)


def test_the_fused_linearisation_advances_the_serial_bias_as_the_estimator(cell, dip):
    """decide's one compiled linearisation advances the serial estimator's applied bias (a ramp towards a
    learnt bias that rotates, then one that does not, then none) and applies it to the roller as
    ``ToolFrameEstimator.advance`` and ``apply_bias`` then the separate calls do: the estimator's buffer, the
    context and the problem's array bitwise, cycle by cycle."""
    plan, _pol, corr = dip
    pols = [QpOffsets(), QpOffsets()]
    sers = []
    for p in pols:
        c = OnlineCorrector(cell, plan, p)
        sers.append(c.estimator.serial)
    assert pols[0]._lin_fill is not None
    pols[1]._lin_fill = None
    rng = np.random.default_rng(11)
    learnt = (np.r_[2e-3, -1e-3, 5e-4, 1e-3, -2e-3, 5e-4], np.r_[-1e-3, 0.0, 2e-3, 0.0, 0.0, 0.0],
              np.zeros(6))
    moved = set()
    for k in range(60, 90):
        b = learnt[(k - 60) // 10]
        for s in sers:
            s.bias[:] = b
        st = _state(cell, corr, rng, k)
        before = sers[0].applied.copy()
        for p in pols:
            p.linearise(st, fill=True)
        assert pols[0]._fused and not pols[1]._fused
        np.testing.assert_array_equal(sers[0]._E, sers[1]._E)
        np.testing.assert_array_equal(pols[0].ctx.buffer, pols[1].ctx.buffer)
        np.testing.assert_array_equal(pols[0].problem._buf, pols[1].problem._buf)
        moved.add((bool(np.any(sers[0].applied != before)), bool(sers[0]._bias_rot)))
    assert moved >= {(True, True), (True, False)}
    assert not sers[0].applied.any()                    # the last learnt bias (none) reached


def test_decide_from_the_owner_array_equals_the_explicit_and_the_separate_calls(cell, wrist_dip_plan):
    """A closed-loop run of the simulator's uncalibrated world (a serial bias that is learnt and ramped in)
    replayed through three QP correctors: decide's compiled calls reading their inputs from the corrector's
    buffer (the based kernels), the same kernels given the arrays, and the separate calls (linearise, fill,
    solve, output): the commands bitwise equal."""
    from planner.scenarios import crop_plan
    from planner.simulate import Truth, simulate

    plan = crop_plan(wrist_dip_plan, 0, 400)
    r = simulate(cell, plan, QpOffsets(), seed=1, record=True, truth=Truth.uncalibrated(cell))
    pols = [QpOffsets(), QpOffsets(), QpOffsets()]
    corrs = [OnlineCorrector(cell, plan, p) for p in pols]
    pols[1]._inputs_owner = lambda *a: (*a, None)           # type: ignore[method-assign]
    pols[2]._lin_fill = pols[2]._post = None
    based, biased = 0, 0
    for m in r.measurements:
        cmds = [c.step(m) for c in corrs]
        based += pols[0]._based
        biased += bool(corrs[0].estimator.serial.applied.any())
        assert not pols[1]._based
        for c in cmds[1:]:
            for f in ("platform_pose", "platform_theta", "T_robot_flange", "correction"):
                assert getattr(c, f).tobytes() == getattr(cmds[0], f).tobytes(), f
            assert (c.status, c.trigger) == (cmds[0].status, cmds[0].trigger)
    assert based > 0.9 * len(r.measurements) and biased > 0.5 * len(r.measurements)
