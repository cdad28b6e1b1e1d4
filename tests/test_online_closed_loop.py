"""The closed loop on a plan whose platform moves: policies follow the plan (exact plant), the estimator
learns a real platform error (noise, dropouts, a blackout), bad / missed cycles and implausible inputs."""

import math

import numpy as np
import pytest

from kinematics.cell import Cell
from kinematics.errors import InvalidInputError
from kinematics.transforms import inv_T
from planner.online import (
    Measurement,
    NoCorrection,
    OnlineCorrector,
    QpOffsets,
    RuleBasedOffsets,
    SafetySupervisor,
    Status,
)
from planner.plan import Plan
from planner.scenarios import WRIST_DIP, crop_plan, default_course_plan
from planner.simulate import SimOptions, Truth, nearest_ik, simulate

POLICIES = [NoCorrection, RuleBasedOffsets, QpOffsets]
EXACT = SimOptions(serial_tau=1e-9, platform_tau=1e-9, spindle_tau=1e-9, platform_feedforward=True,
                   serial_feedforward=1.0, noise_std=1e-9, dropout_prob=0.0, target_visibility=1.0)
"""A plant that reaches every set-point one cycle later, and a perfect sensor."""


def _moving_plan(cell, n=400):
    """A consistent plan (the roller path of Test Two's start, J5 >= 8 deg: no trigger fires) whose platform
    swings 8 mm in x and 3 deg about y; serial joints by IK of the same roller path on the moving mandrel."""
    p = crop_plan(default_course_plan(WRIST_DIP), 0, n)
    w = 2 * math.pi / p.t[-1]
    pose = np.tile(np.asarray(cell.pose_home, float), (p.n, 1))
    pose[:, 0] += 0.004 * (1 - np.cos(w * p.t))
    pose[:, 4] += math.radians(1.5) * (1 - np.cos(w * p.t))
    T_wr = cell.T_world_mandrel(pose, p.phi) @ p.T_mandrel_roller
    T_rf = inv_T(cell.T_world_robot) @ T_wr @ inv_T(cell.T_flange_roller)
    q = np.empty_like(p.q)
    prev = p.q[0]
    for k in range(p.n):
        prev = nearest_ik(cell.robot, T_rf[k], prev)
        q[k] = prev
    return Plan(t=p.t, s=p.s, q=q, pose=pose, phi=p.phi, theta=cell.platform.ik(pose),
                T_mandrel_roller=p.T_mandrel_roller, meta=dict(p.meta))


@pytest.fixture(scope="module")
def moving(cell):
    plan = _moving_plan(cell)
    assert np.ptp(plan.pose[:, 0]) == pytest.approx(0.008, rel=1e-3)
    assert np.ptp(plan.pose[:, 4]) == pytest.approx(math.radians(3.0), rel=1e-3)
    return plan


def _rel_mm(log):
    n = log.length
    return np.linalg.norm(log.rel_err[:n, :3], axis=1) * 1e3


@pytest.mark.parametrize("policy", POLICIES)
def test_every_policy_follows_a_moving_platform_plan(cell, moving, policy):
    r = simulate(cell, moving, policy(), options=EXACT)
    assert r.metrics.completed
    L = r.log
    n = L.length
    assert n == moving.n
    assert np.abs(L.pose[:n, :3] - L.pose_plan[:n, :3]).max() <= 1e-3          # platform within 1 mm
    assert np.degrees(np.abs(L.J[:n] - L.J_plan[:n]).max()) <= 0.5              # serial joints within 0.5 deg
    assert _rel_mm(L).max() <= 0.1                                              # relative pose within 0.1 mm
    if policy is NoCorrection:              # reproduces the plan
        assert np.abs(L.pose_cmd[1:n] - L.pose_plan[1:n]).max() < 1e-9


STATED = (1e-3, 0.7e-3, 1e-3, 0.0044, 0.0046, 0.0036)       # the platform's stated accuracy (DESIGN.md)
CALIB = (3.3e-3 / math.sqrt(3), 3.3e-3 / math.sqrt(3), 3.3e-3 / math.sqrt(3), 0.0, 0.0, 0.0)   # 3.3 mm


@pytest.mark.slow
@pytest.mark.parametrize("error", [STATED, CALIB], ids=["stated_accuracy", "uncalibrated_3.3mm"])
def test_a_constant_platform_error_is_learnt(cell, moving, error):
    """Noise, 2 % dropouts and a 0.5 s blackout: after 1 s every correcting policy's relative error (p95 of the
    cycles; the servo lag without feed-forward adds a velocity-dependent part the bias cannot hold through
    the blackout) is < 20 % of the uncorrected one (its median)."""
    truth = Truth("error", platform_error=error, blackout=(1.6, 2.1))
    out = {}
    for pol in POLICIES:
        r = simulate(cell, moving, pol(), seed=3, truth=truth)
        assert r.metrics.completed, (pol.__name__, r.fault)
        L = r.log
        after = L.t[:L.length] >= 1.0
        out[pol.name] = _rel_mm(L)[after]
        if pol is not NoCorrection:
            est = r.corrector.estimator
            assert est.accepted > 0.8 * (est.accepted + est.rejected)
    base = float(np.median(out["none"]))
    assert base > 1.0
    for name in ("rule", "qp"):
        assert float(np.percentile(out[name], 95)) < 0.2 * base, name


def _clean_run(cell, plan, policy):
    r = simulate(cell, plan, policy(), seed=5, record=True, options=SimOptions(dropout_prob=0.0))
    assert r.metrics.completed
    return r.measurements


def _replay(cell, plan, policy, ms):
    corr = OnlineCorrector(cell, plan, policy())
    return [corr.step(m) for m in ms], corr


@pytest.mark.parametrize("policy", [RuleBasedOffsets, QpOffsets])
def test_one_bad_or_missed_cycle_changes_the_next_command_no_more_than_a_clean_cycle(cell, moving, policy):
    ms = _clean_run(cell, moving, policy)
    k = int(np.argmax(np.abs(np.diff(moving.pose[:, 0]))))                # the fastest platform move
    clean, _ = _replay(cell, moving, policy, ms)
    bad_ms = list(ms)
    m = ms[k]
    bad_ms[k] = Measurement(m.t, np.full(6, np.nan), m.phi, m.theta, m.frame)
    bad, _ = _replay(cell, moving, policy, bad_ms)
    missed, _ = _replay(cell, moving, policy, ms[:k] + ms[k + 1:])
    assert bad[k].status == Status.BAD_INPUT
    nxt_bad, nxt_missed = bad[k + 1], missed[k]                           # both answer measurement k + 1
    ref, prev = clean[k + 1], clean[k]
    step_pose = np.abs(ref.platform_pose - prev.platform_pose).max()
    step_pos = np.linalg.norm(ref.T_robot_flange[:3, 3] - prev.T_robot_flange[:3, 3])
    assert step_pose > 0 and step_pos > 0
    for got in (nxt_bad, nxt_missed):
        assert got.status in (Status.OK, Status.FALLBACK)
        assert np.abs(got.platform_pose - ref.platform_pose).max() <= step_pose
        assert np.linalg.norm(got.T_robot_flange[:3, 3] - ref.T_robot_flange[:3, 3]) <= step_pos


def test_implausible_inputs_are_bad_input_and_change_nothing(cell, moving):
    corr = OnlineCorrector(cell, moving, QpOffsets())
    dt = moving.dt
    for k in range(20):
        good = corr.step(Measurement(k * dt, moving.q[k], float(moving.phi[k]), moving.theta[k], None))
        assert good.status == Status.OK
    k = 20
    q, phi, th = moving.q[k], float(moving.phi[k]), moving.theta[k]
    J = cell.robot.controller_from_dh(q)
    cases = {
        "time +1 s": Measurement(k * dt + 1.0, q, phi, th, None),
        "time -1 s": Measurement(k * dt - 1.0, q, phi, th, None),
        "negative time": Measurement(-0.5, q, phi, th, None),
        "same time again": Measurement((k - 1) * dt, q, phi, th, None),
        "spindle glitch 3 rad": Measurement(k * dt, q, phi + 3.0, th, None),
        "controller-convention joints": Measurement(k * dt, J, phi, th, None),
        "crank jump": Measurement(k * dt, q, phi, th + 0.3, None),
        "None": None,
        "not a measurement": (k * dt, q, phi),
    }
    for name, m in cases.items():
        cmd = corr.step(m)
        assert cmd.status == Status.BAD_INPUT, name
        assert np.array_equal(cmd.correction, good.correction), name
        assert np.array_equal(cmd.platform_pose, good.platform_pose), name
        assert np.array_equal(cmd.T_robot_flange, good.T_robot_flange), name
        assert cmd.info and cmd.info["reason"], name
    # the loop goes on: the next real cycle (9 calls later: within one cycle of the expected time) is used
    k2 = k + len(cases) - 1
    ok = corr.step(Measurement(k2 * dt, moving.q[k2], float(moving.phi[k2]), moving.theta[k2], None))
    assert ok.status != Status.BAD_INPUT


def test_a_plan_for_another_cell_and_a_shared_policy_supervisor_or_estimator_are_refused(cell, moving):
    other = Cell.default()
    wrong = Plan(t=moving.t, s=moving.s, q=moving.q + np.r_[0.0, 0.05, 0, 0, 0, 0], pose=moving.pose, phi=moving.phi,
                 theta=moving.theta, T_mandrel_roller=moving.T_mandrel_roller, meta={})
    with pytest.raises(InvalidInputError, match="sample 0"):
        OnlineCorrector(other, wrong, NoCorrection())
    named = Plan(t=moving.t, s=moving.s, q=moving.q, pose=moving.pose, phi=moving.phi, theta=moving.theta,
                 T_mandrel_roller=moving.T_mandrel_roller, meta={"cell": {"name": "denso_cell"}})
    with pytest.raises(InvalidInputError, match="denso_cell"):
        OnlineCorrector(cell, named, NoCorrection())
    pol = QpOffsets()
    first = OnlineCorrector(cell, moving, pol)
    with pytest.raises(InvalidInputError, match="already bound"):
        OnlineCorrector(cell, moving, pol)
    assert first.step(Measurement(0.0, moving.q[0], 0.0, None, None)).status == Status.OK
    # the supervisor's and the estimator's state live in their corrector's buffers: one corrector each
    for what in ("supervisor", "estimator"):
        with pytest.raises(InvalidInputError, match=f"{what}: .*already bound"):
            OnlineCorrector(cell, moving, NoCorrection(), **{what: getattr(first, what)})
    mine = OnlineCorrector(cell, moving, NoCorrection(), supervisor=SafetySupervisor(cell, moving.dt))
    assert mine.step(Measurement(0.0, moving.q[0], 0.0, None, None)).status == Status.OK


def test_one_safe_set_is_nested_and_read_by_the_nlp_the_qp_and_the_supervisor(cell):
    """The NLP's margins are at least the QP's, which are at least the supervisor's (so an NLP plan never
    starts the QP outside its margins, and the QP's margins hold before the supervisor must); each layer reads
    its tier from constraints.safe_set; a tier that is not nested is refused by name."""
    import dataclasses

    from constraints import safe_set as S
    from planner.decompose.nlp import NlpOptions
    from planner.online import QpOptions, SafetySupervisor

    S.check_nested()
    o, q = NlpOptions(), QpOptions()
    assert (o.joint_margin, o.crank_margin, o.wrist_margin, o.min_tangency) == \
        (S.PLAN.joint_margin, S.PLAN.crank_margin, S.PLAN.wrist_margin, S.PLAN.min_tangency)
    assert (q.joint_margin, q.crank_margin, q.wrist_margin, q.min_tangency) == \
        (S.POLICY.joint_margin, S.POLICY.crank_margin, S.POLICY.wrist_margin, S.POLICY.min_tangency)
    assert SafetySupervisor(cell, 0.008).safe is S.SUPERVISOR
    assert S.SUPERVISOR.wrist_margin > S.WRIST_STOP
    with pytest.raises(ValueError, match="crank_margin"):
        S.check_nested(middle=dataclasses.replace(S.POLICY, crank_margin=0.03))
