"""planner.online.fast_cycle and the compiled estimator update: the compiled common cycle computes the Python
reference path's commands bitwise, and every cycle that is not the common case runs the reference path."""

import collections
import math

import numpy as np
import pytest
from test_online_corrector import _World

from kinematics.transforms import make_T, so3_exp
from planner.online import Measurement, NoCorrection, OnlineCorrector, QpOffsets, RuleBasedOffsets, Status
from planner.online import fast_cycle as fc
from planner.online.compensation import PlatformPoseEstimator, ToolFrameEstimator
from planner.online.scalar import euler_zyx
from planner.scenarios import crop_plan


@pytest.fixture(scope="module")
def plan(wrist_dip_plan):
    return crop_plan(wrist_dip_plan, 0, 900)


def _same(a, b):
    """Two commands equal bitwise (arrays), and in status, trigger and the reason of a repeat or hold."""
    for f in ("platform_pose", "platform_theta", "T_robot_flange", "correction"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.tobytes() == y.tobytes(), f
    assert (a.t, a.k, a.status, a.trigger) == (b.t, b.k, b.status, b.trigger)
    ra = (a.info or {}).get("reason", "")
    rb = (b.info or {}).get("reason", "")
    assert ra == rb


def _paths(corr):
    """Count, per cycle, which path ran: ``fast`` (the compiled commit), ``bail`` (the compiled commit
    declined: the reference commit ran), ``reference`` (plausibility declined: the whole reference step)."""
    c = collections.Counter()
    fast, ref = corr._commit_fast, corr.step_reference

    def commit_fast(*a):
        out = fast(*a)
        c["fast" if out is not None else "bail"] += 1
        return out

    def step_reference(m):
        c["reference"] += 1
        return ref(m)

    corr._commit_fast = commit_fast
    corr.step_reference = step_reference
    return c


def _world_stream(cell, plan, policy, seed, n):
    """``n`` cycles of the property test's faulty world (NaN, jumps, glitches, outliers, dropouts, duplicate
    and late stamps, frozen sensor) in closed loop with a corrector on the compiled path: its measurements,
    its commands and which path each cycle took."""
    rng = np.random.default_rng(seed)
    corr = OnlineCorrector(cell, plan, policy())
    paths = _paths(corr)
    world = _World(cell, plan, rng)
    q_cmd = plan.q[0].copy()
    cmd = corr.last
    ms, cmds = [], []
    i = 0
    for _ in range(n):
        t = i * plan.dt
        if rng.random() < 0.01:
            t += plan.dt * rng.choice([-125.0, 125.0, -1.0, 0.5])          # time jumps, late, early
        m = world.measurement(i, t, cmd, q_cmd) if rng.random() > 0.003 else None
        cmd = corr.step(m)
        if cmd.status != Status.BAD_INPUT:
            q_cmd = corr.supervisor.q.copy()                                # the robot reaches the command
        i += 1 if rng.random() > 0.01 else 2                               # a missed cycle now and then
        ms.append(m)
        cmds.append(cmd)
    return corr, ms, cmds, paths


@pytest.mark.parametrize("policy", [RuleBasedOffsets, NoCorrection, QpOffsets])
def test_compiled_cycle_equals_the_reference_path_under_faults(cell, plan, policy):
    """The same faulty stream through the compiled path and through ``step_reference`` alone: every command
    bitwise equal, the same counters and holds, the same estimator and supervisor state at the end; and the
    stream exercised the paths (compiled, declined at plausibility; declined after the policy: each hold)."""
    n = 1500 if policy is not QpOffsets else 700
    corr, ms, cmds, paths = _world_stream(cell, plan, policy, 3, n)
    assert corr._fast, "the compiled cycle is not available (numba?)"
    ref = OnlineCorrector(cell, plan, policy())
    for m, c in zip(ms, cmds):
        _same(ref.step_reference(m), c)
    assert corr.counts == ref.counts and corr.holds == ref.holds
    for a, b in ((corr.estimator, ref.estimator), (corr.estimator.serial, ref.estimator.serial)):
        assert a._E.tobytes() == b._E.tobytes() and a._F.tobytes() == b._F.tobytes()
        assert a._hist.tobytes() == b._hist.tobytes() and a._hist_k.tobytes() == b._hist_k.tobytes()
    assert corr.supervisor._st.tobytes() == ref.supervisor._st.tobytes()
    assert corr._S.tobytes() == ref._S.tobytes()
    assert paths["fast"] > n // 4 and paths["reference"] > 0, paths
    assert paths["bail"] >= sum(corr.holds.values())         # every supervisor hold was the reference's
    if policy is NoCorrection:
        assert sum(corr.holds.values()) > 0
    assert paths["fast"] + paths["bail"] + paths["reference"] == n


def test_a_repeated_output_is_checked_as_a_new_one(cell, plan):
    """The rule's ``repeats_outputs`` (the corrector reuses its lists and finiteness verdict of an output
    object returned again): the same faulty stream through a corrector whose rule object does not declare it
    gives every command bitwise, with the triggers and returns the course has."""
    corr, ms, cmds, _ = _world_stream(cell, plan, RuleBasedOffsets, 5, 1500)
    assert corr._repeats
    pol = RuleBasedOffsets()
    pol.repeats_outputs = False                    # type: ignore[misc]
    ref = OnlineCorrector(cell, plan, pol)
    assert not ref._repeats
    for m, c in zip(ms, cmds):
        _same(ref.step(m), c)
    assert corr.counts == ref.counts
    assert {c.trigger for c in cmds} >= {"", "wrist", "wrist:return"}, {c.trigger for c in cmds}


def test_each_uncommon_cycle_goes_to_the_reference(cell, plan):
    """A bad input goes to the reference step (BAD_INPUT with its reason); a failed serial check (a held
    pair) and a failed platform check are declined by the compiled commit and held by the reference one;
    a plain cycle is compiled."""
    corr = OnlineCorrector(cell, plan, RuleBasedOffsets())
    paths = _paths(corr)
    dt = plan.dt
    ok = corr.step(Measurement(0.0, plan.q[0].copy(), float(plan.phi[0]), None, None))
    assert ok.status == Status.OK and paths == {"fast": 1}
    q = plan.q[1].copy()
    q[2] = np.nan
    bad = corr.step(Measurement(dt, q, float(plan.phi[1]), None, None))
    assert bad.status == Status.BAD_INPUT and "q:" in bad.info["reason"] and paths["reference"] == 1
    bad = corr.step(Measurement(dt, plan.q[1].tolist(), float(plan.phi[1]), None, None))   # a list: reference
    assert bad.status == Status.OK and paths["reference"] == 2
    # the last commanded joints far from the plan: the next target is beyond the joint rate -> held
    corr.supervisor.q[:] = plan.q[2] + 0.2
    corr.supervisor.accept_joints(corr.supervisor.q)
    held = corr.step(Measurement(2 * dt, plan.q[2].copy(), float(plan.phi[2]), None, None))
    assert held.status == Status.HOLD and held.info["reason"].startswith("serial:")
    assert paths["bail"] == 1
    # the last commanded cranks far from the plan's: the crank rate fails (the reference shortens the step)
    corr.supervisor.theta[:] += 0.2
    corr.step(Measurement(3 * dt, plan.q[3].copy(), float(plan.phi[3]), None, None))
    assert paths["bail"] == 2


@pytest.mark.parametrize("policy", [RuleBasedOffsets, QpOffsets])
def test_compiled_cycle_equals_the_reference_path_in_the_simulator(cell, plan, policy):
    """A closed-loop run of the simulator's uncalibrated world (serial tool frames, the estimators' re-
    acquisition) replayed through ``step_reference``: the commands the compiled path computed, bitwise."""
    from planner.simulate import Truth, simulate

    r = simulate(cell, crop_plan(plan, 0, 500), policy(), seed=1, record=True,
                 truth=Truth.uncalibrated(cell))
    fast = OnlineCorrector(cell, crop_plan(plan, 0, 500), policy())
    ref = OnlineCorrector(cell, crop_plan(plan, 0, 500), policy())
    paths = _paths(fast)
    for m in r.measurements:
        _same(fast.step(m), ref.step_reference(m))
    assert paths["fast"] > 0.9 * len(r.measurements)
    assert fast.estimator.serial.accepted > 0 and fast.estimator.accepted > 0


def _frames(rng, n, err):
    """Frames of a tool at a slowly moving pose with a model error ``err`` (4x4): noise, outliers, NaN,
    duplicate and future stamps, and a jump of the error (re-acquisition)."""
    out = []
    for i in range(n):
        T = make_T(so3_exp([0.0, 0.001 * i, 0.0]), [0.5 + 1e-4 * i, 0.0, 0.3])
        E = err if i < n // 2 else err @ make_T(np.eye(3), [0.04, 0.0, 0.0])
        T = T @ E @ make_T(so3_exp(rng.normal(scale=3e-5, size=3)), rng.normal(scale=3e-5, size=3))
        stamp = (i - rng.integers(0, 3)) * 0.008
        u = rng.random()
        if u < 0.05:
            T = T @ make_T(so3_exp(rng.normal(size=3) * 0.05), rng.normal(size=3) * 0.01)
        elif u < 0.07:
            T = np.full((4, 4), np.nan)
        elif u < 0.09:
            stamp = (i + 40) * 0.008
        elif u < 0.11:
            stamp = -math.inf
        cov = None if rng.random() < 0.3 else np.diag(rng.uniform(1e-10, 1e-8, 6))
        out.append((i, make_T(so3_exp([0.0, 0.001 * i, 0.0]), [0.5 + 1e-4 * i, 0.0, 0.3]), T, stamp, cov))
    return out


def test_compiled_feed_equals_the_reference():
    """``ToolFrameEstimator.feed`` (compiled) and ``feed_reference`` on the same frames (noise, outliers,
    NaN, future and duplicate stamps, a 40 mm jump of the error that is re-acquired): the same verdicts and
    bitwise the same bias, variances, counters and pending frames."""
    rng = np.random.default_rng(5)
    a = ToolFrameEstimator(0.008, model_error_gradient=(0.05, 0.2))
    b = ToolFrameEstimator(0.008, model_error_gradient=(0.05, 0.2))
    err = make_T(so3_exp([0.0, 0.003, 0.0]), [0.002, -0.001, 0.0])
    verdicts = []
    for i, T_cmd, T, stamp, cov in _frames(rng, 400, err):
        for e in (a, b):
            e.push_command(i, T_cmd)
        va = a.feed(T, stamp, i, cov)
        vb = b.feed_reference(T, stamp, i, cov)
        assert va == vb
        verdicts.append(va)
        for e in (a, b):
            e.advance(i + 1)
        assert a._E.tobytes() == b._E.tobytes() and a._F.tobytes() == b._F.tobytes()
    assert a.reacquired >= 1 and a.accepted > 100 and a.rejected > 20 and not all(verdicts)
    assert a._pending == b._pending


def test_compiled_feed_serial_equals_the_reference(cell):
    """``PlatformPoseEstimator.feed_serial`` (compiled: the frame into the robot base, the covariance's
    diagonal rotated) and ``feed_serial_reference``: bitwise the same serial estimator state."""
    rng = np.random.default_rng(6)
    mk = lambda: PlatformPoseEstimator(cell.T_world_platform, 0.008, T_world_robot=cell.T_world_robot)  # noqa: E731
    a, b = mk(), mk()
    assert a._RR_exact
    T_wr = np.asarray(cell.T_world_robot, float)
    err = make_T(so3_exp([0.001, 0.0, 0.0]), [0.001, 0.0, -0.001])
    for i, T_cmd, T, stamp, cov in _frames(rng, 300, err):
        for e in (a, b):
            e.serial.push_command(i, T_cmd)
        assert a.feed_serial(T_wr @ T, stamp, i, cov) == b.feed_serial_reference(T_wr @ T, stamp, i, cov)
        assert a.serial._E.tobytes() == b.serial._E.tobytes()
        assert a.serial._F.tobytes() == b.serial._F.tobytes()
    assert a.serial.accepted > 50


def test_compiled_plausibility_verdicts_equal_the_reference(cell, plan):
    """The compiled plausibility check and ``_implausible`` agree on random (mostly implausible) reads:
    time jumps, encoder and crank jumps, spindle glitches, NaN, infinities."""
    corr = OnlineCorrector(cell, plan, NoCorrection())
    corr.step(Measurement(0.0, plan.q[0].copy(), float(plan.phi[0]), None, None))
    pre = corr._fast[0]
    rng = np.random.default_rng(7)
    n_bad = 0
    for _ in range(3000):
        t = corr.dt * (1 + rng.choice([0.0, 0.5, 1.0, 1.9, 2.1, -1.0], p=[0.5, 0.1, 0.1, 0.1, 0.1, 0.1]))
        q = plan.q[1] + rng.normal(scale=rng.choice([1e-4, 1e-2, 0.05]), size=6)
        th = None if rng.random() < 0.3 else corr._safe_theta + rng.normal(scale=rng.choice([1e-4, 0.05]),
                                                                          size=6)
        phi = float(plan.phi[1] + rng.normal(scale=rng.choice([1e-4, 0.5])))
        u = rng.random()
        if u < 0.05:
            q[rng.integers(6)] = np.nan
        elif u < 0.08:
            phi = math.inf
        elif u < 0.1 and th is not None:
            th[rng.integers(6)] = -math.inf
        m = Measurement(float(t), q, phi, th, None)
        B = corr._B.copy()
        if not corr._jfast:                                                # the kernel's, or the caller's
            B[fc.O_JM:fc.O_JM + 6] = corr._MT_q @ q + corr._c_J
        code = pre(q, q if th is None else th, th is not None, float(t), phi, B)
        reason = corr._implausible(m)
        assert (code != 0) == bool(reason), reason
        n_bad += bool(reason)
    assert 300 < n_bad < 2700


def test_compiled_estimate_equals_the_estimator(cell, plan):
    """The plausibility call with the platform estimate (a policy that uses it, no sensor frame) writes
    ``estimate(k)`` of the estimator (its applied bias advanced, with and without a rotation) and
    ``T_platform_world`` times it and that frame's pose vector, bitwise those of a second, identical
    estimator run in Python."""
    a = OnlineCorrector(cell, plan, NoCorrection())
    b = OnlineCorrector(cell, plan, NoCorrection())
    for corr in (a, b):
        corr.step(Measurement(0.0, plan.q[0].copy(), float(plan.phi[0]), None, None))
    pre_est = a._fast[2]
    ea, eb = a.estimator, b.estimator
    rng = np.random.default_rng(11)
    home = np.asarray(cell.platform.home_pose, float)
    q = plan.q[1].copy()
    n_rot = 0
    for trial in range(40):
        bias = rng.normal(scale=2e-3, size=6)
        if trial % 3 == 0:
            bias[3:] = 0.0                                   # translation only
        k = 5 + 3 * trial + int(rng.integers(3))
        for e in (ea, eb):
            e.bias[:] = bias
            for j in range(k - 6, k + 1):
                if rng.random() < 0.8:                       # holes: model() takes the nearest older
                    pose = home + rng.normal(scale=[5e-3] * 3 + [2e-2] * 3)
                    e.push_command(j, cell.T_world_platform @ make_T(so3_exp(pose[3:]), pose[:3]))
        # the same random histories for both
        eb._hist[:], eb._hist_k[:] = ea._hist, ea._hist_k
        B = a._B                      # the estimator's buffers are views of it: written in place
        if not a._jfast:
            B[fc.O_JM:fc.O_JM + 6] = a._MT_q @ q + a._c_J
        a._t_good, a._since = 0.0, 0    # the last good read at t = 0: plausible at t = dt
        code = pre_est(q, q, False, plan.dt, float(plan.phi[1]), B, a._I, k)
        assert code == 0
        T_wt, T_pt = a.state.T_world_top, a._T_pt
        S = a._S
        T_ref = eb.estimate(k, np.empty((4, 4)))
        n_rot += bool(eb._bias_rot)
        assert T_wt.tobytes() == T_ref.tobytes()
        assert ea._E.tobytes() == eb._E.tobytes()
        T_pt_ref = np.dot(b.T_platform_world, T_ref)
        assert T_pt.tobytes() == T_pt_ref.tobytes()
        # the estimated pose: the reference path's position rows and euler_zyx angles
        assert S[fc.ST_POSE, :3].tobytes() == T_pt_ref[:3, 3].tobytes()
        assert S[fc.ST_POSE, 3:].tobytes() == np.array(euler_zyx(T_pt_ref[:3, :3])).tobytes()
    assert n_rot > 10
