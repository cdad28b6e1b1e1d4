"""planner.simulate.servo: joint servo (feed-forward / lag, limits), nearest IK, the Fanuc's stops."""

import math

import numpy as np
import pytest

from kinematics.cell import Cell
from kinematics.errors import InvalidInputError, UnreachableError
from kinematics.transforms import trans
from planner.simulate.servo import WRIST_ZONE, JointServo, SerialController, nearest_ik

DT = 0.008


def test_servo_tracks_a_ramp_one_cycle_late_with_feedforward():
    s = JointServo(0.02, [10.0], [100.0], DT)
    s.reset([0.0])
    v = 0.5
    xs = [s.step([v * DT * (k + 1)])[0] for k in range(50)]
    # after the start transient the position equals the previous command exactly (no steady lag)
    assert xs[-1] == pytest.approx(v * DT * 50, abs=1e-9)


def test_servo_lag_without_feedforward_is_first_order():
    tau = 0.02
    s = JointServo(tau, [1e3], [1e6], DT, feedforward=False)
    s.reset([0.0])
    e = [1.0 - s.step([1.0])[0] for _ in range(5)]
    ratios = np.array(e[1:]) / np.array(e[:-1])
    assert np.allclose(ratios, math.exp(-DT / tau), rtol=1e-9)


def test_servo_respects_rate_and_acceleration_limits():
    s = JointServo(0.005, [1.0, 2.0], [5.0, 50.0], DT)
    s.reset([0.0, 0.0])
    x_prev, v_prev = s.x.copy(), np.zeros(2)
    for _ in range(200):
        x = s.step([10.0, -10.0])
        v = (x - x_prev) / DT
        assert np.all(np.abs(v) <= [1.0 + 1e-12, 2.0 + 1e-12])
        assert np.all(np.abs(v - v_prev) <= np.array([5.0, 50.0]) * DT + 1e-12)
        x_prev, v_prev = x, v


def test_servo_rejects_bad_parameters():
    with pytest.raises(InvalidInputError, match="tau"):
        JointServo(0.0, [1.0], [1.0], DT)
    with pytest.raises(InvalidInputError, match="v_max"):
        JointServo(0.01, [-1.0], [1.0], DT)


def test_nearest_ik_round_trip_and_continuity():
    robot = Cell.default().robot
    rng = np.random.default_rng(3)
    for q in robot.random_q(20, rng, margin=0.2):
        T = robot.fk(q)
        q2 = nearest_ik(robot, T, q + 0.01)
        assert np.allclose(robot.fk(q2), T, atol=1e-10)
        assert np.allclose(q2, q, atol=1e-8)


def test_nearest_ik_out_of_reach():
    robot = Cell.default().robot
    with pytest.raises(UnreachableError):
        nearest_ik(robot, trans(5.0, 0.0, 0.0), robot.home)


def _controller_at(J):
    cell = Cell.default()
    c = SerialController(cell.robot, DT)
    c.reset(cell.robot.dh_from_controller(np.asarray(J, float)))
    return cell, c


def test_stops_at_the_joint_limit():
    J0 = np.radians([0.0, 20.0, 10.0, 0.0, 118.0, 0.0])
    cell, c = _controller_at(J0)
    r = cell.robot
    for k in range(400):
        J = J0.copy()
        J[4] = math.radians(118.0) + math.radians(10.0) * (k + 1) * DT      # 10 deg/s past 120
        c.step(r.fk(r.dh_from_controller(J)), (k + 1) * DT)
        if c.stopped:
            break
    assert c.fault is not None and c.fault.kind == "joint_limit" and c.fault.joint == 5
    assert c.fault.value == pytest.approx(math.radians(120.0))
    # the stop happens when the command passes the limit: 2 deg at 10 deg/s = 0.2 s (+ one cycle)
    assert c.fault.t == pytest.approx(0.2, abs=3 * DT)
    q_stop = c.q.copy()
    c.step(r.fk(r.dh_from_controller(J0)), 9.0)
    assert np.array_equal(c.q, q_stop)       # a stopped robot holds


def test_stops_in_the_wrist_zone():
    J0 = np.radians([0.0, 20.0, 10.0, 30.0, 8.0, 0.0])
    cell, c = _controller_at(J0)
    r = cell.robot
    for k in range(400):
        J = J0.copy()
        J[4] = math.radians(8.0) - math.radians(5.0) * (k + 1) * DT
        c.step(r.fk(r.dh_from_controller(J)), (k + 1) * DT)
        if c.stopped:
            break
    assert c.fault.kind == "wrist_singularity"
    assert abs(c.fault.value) <= WRIST_ZONE
    assert abs(c.fault.value) > WRIST_ZONE - math.radians(5.0) * DT * 1.5
