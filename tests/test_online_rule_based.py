"""planner.online.rule_based: the §6.5 offset generator (triggers, offsets, release on the plan)."""

import math

import numpy as np
import pytest

from planner.online import PlanData, RuleBasedOffsets, RuleOptions, elbow_index
from planner.online.policy import CellState
from planner.scenarios import critical_window, crop_plan
from planner.simulate import simulate


@pytest.fixture(scope="module")
def dip_plan(cell, wrist_dip_plan):
    plan = wrist_dip_plan
    J = cell.robot.controller_from_dh(plan.q)
    k0, k1 = critical_window(plan, cell, np.abs(J[:, 4]) < math.radians(8.0))
    return crop_plan(plan, k0, k1)


def test_elbow_index_is_the_jacobian_singularity(cell):
    """|det| of the wrist centre's (radial, z) Jacobian in (q2, q3) is a2 * l3 * sin(index)."""
    robot = cell.robot
    p = robot.params
    l3 = math.hypot(p.a[3], p.d[3])
    rng = np.random.default_rng(0)
    h = 1e-6
    for q in robot.random_q(30, rng, margin=0.1):
        def rz(qq):
            w = robot.wrist_center(qq)
            return np.array([math.hypot(w[0], w[1]), w[2]])
        cols = []
        for j in (1, 2):
            e = np.zeros(6)
            e[j] = h
            cols.append((rz(q + e) - rz(q - e)) / (2 * h))
        det = abs(np.linalg.det(np.column_stack(cols)))
        assert det == pytest.approx(p.a[2] * l3 * math.sin(float(elbow_index(robot, q))), rel=1e-5, abs=1e-9)


def _carried(cell, q, pose_from, pose_to):
    """Serial joints after the robot follows the platform from ``pose_from`` to ``pose_to`` (Eq. 6-46 on
    the robot's own pose, nearest IK)."""
    from kinematics.transforms import T_from_pose, inv_T
    from planner.online import compensation_constant
    from planner.simulate import nearest_ik

    Twp = cell.T_world_platform
    T_ws = cell.T_world_robot @ cell.robot.fk(q)
    T_new = compensation_constant(Twp @ T_from_pose(pose_to), Twp @ T_from_pose(pose_from), T_ws)
    return nearest_ik(cell.robot, inv_T(cell.T_world_robot) @ T_new, q)


def _absolute(data, k, offset):
    """The platform pose a rule offset commands at sample ``k``: ``T(plan.pose[k]) T(offset)``."""
    from kinematics.transforms import T_from_pose, pose_from_T

    return pose_from_T(T_from_pose(data.plan.pose[k]) @ T_from_pose(offset))


def _state(cell, data, q, q_prev, k):
    r = cell.robot
    pose = np.array(cell.pose_home, float)
    return CellState(data, t=k * 0.008, k=k, k_next=k + 1, q=q.copy(), J=r.controller_from_dh(q),
                     J_prev=r.controller_from_dh(q_prev), phi=0.0, pose=pose.copy(), pose_cmd=pose.copy(),
                     theta=cell.platform.ik(pose))


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_wrist_offset_pushes_j5_away_from_zero(cell, dip_plan, side):
    """Eq. 6-20/6-23: coming towards zero from either side, the offset increases |J5| (predicted by the
    IK of the compensated target)."""
    r = cell.robot
    data = PlanData.build(cell, dip_plan)
    pol = RuleBasedOffsets()
    pol.bind(cell, data, dip_plan.dt)
    k = int(np.argmin(np.abs(data.J[:, 4])))
    q = dip_plan.q[k].copy()
    J = r.controller_from_dh(q)
    J[4] = side * math.radians(3.9)
    q = r.dh_from_controller(J)
    Jp = J.copy()
    Jp[4] = side * math.radians(4.0)                     # previous cycle: |J5| was larger (approaching zero)
    st = _state(cell, data, q, r.dh_from_controller(Jp), k)
    out = pol.decide(st)
    assert out.trigger == "wrist"
    target = _absolute(data, k, out.target)          # the offset is relative to the plan's pose
    rot = np.degrees(np.linalg.norm(target[3:] - st.pose[3:]))
    assert rot == pytest.approx(4.0, rel=0.05)
    q_new = _carried(cell, q, st.pose, target)
    dJ5 = math.degrees(r.controller_from_dh(q_new)[4] - r.controller_from_dh(q)[4])
    assert side * dJ5 > 3.0


def test_joint_limit_offset_moves_away_from_the_limit(cell, dip_plan):
    r = cell.robot
    data = PlanData.build(cell, dip_plan)
    pol = RuleBasedOffsets(RuleOptions(joint_threshold=math.radians(0.2)))
    pol.bind(cell, data, dip_plan.dt)
    k = 10
    J = r.controller_from_dh(dip_plan.q[k])
    J[3] = r.limits.upper[3] - math.radians(0.1)         # J4 at 199.9 deg
    q = r.dh_from_controller(J)
    st = _state(cell, data, q, q, k)
    out = pol.decide(st)
    assert out.trigger == "joint4"
    q_new = _carried(cell, q, st.pose, _absolute(data, k, out.target))
    assert r.controller_from_dh(q_new)[3] < J[3] - math.radians(3.0)


def test_elbow_trigger_and_offset_improve_the_index(cell, dip_plan):
    r = cell.robot
    data = PlanData.build(cell, dip_plan)
    pol = RuleBasedOffsets(RuleOptions(elbow_threshold=math.radians(3.0)))
    pol.bind(cell, data, dip_plan.dt)
    k = 10
    q = dip_plan.q[k].copy()
    assert float(elbow_index(r, q)) > math.radians(3.0)
    st = _state(cell, data, q, q, k)
    assert pol.decide(st).trigger == ""
    # the same state with the elbow index forced inside the band is detected
    p = r.params
    q2 = q.copy()
    q2[2] = -math.atan2(p.d[3], p.a[3]) + math.radians(2.0)
    st2 = _state(cell, data, q2, q2, k)
    assert pol.decide(st2).trigger == "elbow"                # the idle policy fires on it


def test_release_on_the_plan_gives_one_episode(cell, dip_plan):
    """Test Two, cropped: the rule triggers once, holds, returns home once; no chattering."""
    r = simulate(cell, dip_plan, RuleBasedOffsets(), seed=0)
    assert r.metrics.completed
    trig = r.log.trimmed("trigger")
    labels = [t for i, t in enumerate(trig) if i == 0 or t != trig[i - 1]]
    assert labels.count("wrist") == 1 and labels.count("wrist:return") == 1
    assert r.metrics.min_abs_j5 > math.radians(3.5)
    # the platform is back home at the end
    assert np.abs(r.log.trimmed("pose")[-1] - cell.pose_home).max() < 1e-6


def test_plan_indices_are_the_constraints_triggers(cell, wrist_dip_plan):
    """The bound policy's plan trigger indices equal the constraints' triggers (wrist, elbow exact, shoulder
    thesis) and elbow_index is |elbow_trigger(mode="exact").value| — checked against the old closed forms."""
    from constraints.singularity import elbow_trigger

    robot = cell.robot
    p = robot.params
    q = robot.random_q(200, np.random.default_rng(3))
    # the pre-constraints definition: angular distance of q3 + atan2(d4, a3) from {0, pi}
    a = np.abs(np.remainder(q[:, 2] + p.theta_offset[2] + math.atan2(p.d[3], p.a[3]) + np.pi, 2 * np.pi)
               - np.pi)
    assert np.allclose(elbow_index(robot, q), np.minimum(a, np.pi - a), atol=1e-12)
    assert np.allclose(elbow_index(robot, q), np.abs(elbow_trigger(robot, q, mode="exact").value), atol=0)
    plan = wrist_dip_plan
    pol = RuleBasedOffsets()
    pol.bind(cell, PlanData.build(cell, plan), 0.008)
    S = pol.options
    J = robot.controller_from_dh(plan.q)
    wc = robot.wrist_center(plan.q)
    tr = pol.plan_triggers
    assert np.array_equal(tr.wrist, np.abs(J[:, 4]) <= S.wrist_threshold)
    assert tr.wrist.any()
    assert np.array_equal(tr.elbow, elbow_index(robot, plan.q) <= S.elbow_threshold)
    assert np.array_equal(tr.shoulder, (np.abs(wc[:, 0]) <= S.shoulder_threshold)
                          & (np.abs(wc[:, 1]) <= S.shoulder_threshold))


def test_decide_repeats_its_output_only_while_nothing_changes(cell, dip_plan):
    """Test Two, cropped: every output names the policy's state after its cycle (label, target), and decide
    returns its previous output object again only while the mode, trigger and target stay the same."""
    pol = RuleBasedOffsets()
    seen = []
    decide = pol.decide

    def spy(state):
        out = decide(state)
        seen.append((out, pol.mode, pol.trigger, pol.joint, pol.target))
        return out

    pol.decide = spy  # type: ignore[method-assign]
    assert simulate(cell, dip_plan, pol, seed=0).metrics.completed
    for out, mode, trig, joint, target in seen:
        label = "" if mode == "idle" else (f"joint{joint + 1}" if trig == "joint" else trig)
        assert out.trigger == label + (":return" if mode == "return" else "")
        assert out.target is target and not out.target_velocity.any()
    assert {m for _, m, *_ in seen} == {"idle", "hold", "return"}
    repeated = 0
    for a, b in zip(seen, seen[1:]):
        if b[0] is a[0]:
            repeated += 1
            assert b[1:4] == a[1:4] and b[4] is a[4]
    assert 0 < repeated < len(seen) - 1
