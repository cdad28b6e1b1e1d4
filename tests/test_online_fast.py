"""planner.online.scalar: the scalar twins equal the batched kinematics.transforms functions."""

import math

import numpy as np
import pytest

from kinematics.transforms import T_from_pose, euler_zyx_from_matrix, pose_error, so3_exp, so3_log
from planner.online.scalar import (
    T_from_pose_into,
    all_finite,
    euler_zyx,
    pose_error_into,
    rot_exp_into,
    rot_log,
)

rng = np.random.default_rng(2)


def test_twins_equal_the_batched_functions():
    out4, out3, out6 = np.empty((4, 4)), np.empty((3, 3)), np.empty(6)
    for _ in range(200):
        pose = np.r_[rng.normal(size=3), rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)]
        T = T_from_pose(pose)
        assert np.allclose(T_from_pose_into(pose, out4), T, atol=1e-15)
        assert np.allclose(euler_zyx(T[:3, :3]), euler_zyx_from_matrix(T[:3, :3]), atol=1e-12)
        w = rng.normal(size=3) * rng.choice([1e-10, 1e-3, 1.0])
        assert np.allclose(rot_exp_into(*w, out3), so3_exp(w), atol=1e-14)
        R = so3_exp(w)
        assert np.allclose(rot_log(R), so3_log(R), atol=1e-12)
        T2 = T_from_pose(pose + rng.normal(size=6) * 0.1)
        assert np.allclose(pose_error_into(T, T2, out6), pose_error(T, T2), atol=1e-12)


def test_all_finite():
    assert all_finite(np.zeros(6))
    for bad in (math.nan, math.inf, -math.inf):
        a = np.zeros(6)
        a[3] = bad
        assert not all_finite(a)
    assert not all_finite(np.array([1e308, 1e308, math.nan]))
    assert all_finite(np.array([1e308, 1e308]))           # the sum overflows, the elements do not


def test_arm_factors_equal_the_constraints_definitions():
    """ArmFactors (the 8 ms loop's elbow angle and shoulder distance) = constraints.singularity on random
    q."""
    from constraints.singularity import elbow_trigger, factor_gradients, singularity_factors
    from kinematics.cell import Cell
    from planner.online.scalar import ArmFactors

    robot = Cell.default().robot
    arm = ArmFactors.from_robot(robot)
    grad = np.full(6, np.nan)
    qs = robot.random_q(300, np.random.default_rng(7))
    # near the elbow
    qs[:20, 2] = -arm.phase + rng.choice([0.0, math.pi], 20) + rng.normal(scale=1e-3, size=20)
    for q in qs:
        f = singularity_factors(robot, q)
        G = factor_gradients(robot, q)
        assert arm.elbow_distance(float(q[2])) == pytest.approx(
            abs(float(elbow_trigger(robot, q, 0.0, mode="exact").value)), abs=1e-12)
        # the angle and the factor [m]: |elbow| = hypot(a3, w) sin(distance)
        assert math.hypot(arm.a3, arm.w) * math.sin(arm.elbow_distance(float(q[2]))) == pytest.approx(
            abs(float(f.elbow)), abs=1e-12)
        r = arm.shoulder_into(float(q[1]), float(q[2]), grad)
        s = 1.0 if float(f.shoulder) >= 0.0 else -1.0
        assert r == pytest.approx(abs(float(f.shoulder)), abs=1e-12)
        assert np.abs(grad - s * G[1]).max() < 1e-12
        # independent cross-check: the wrist centre's distance from joint 1's axis (base z axis here)
        assert r == pytest.approx(math.hypot(*robot.wrist_center(q)[:2]), abs=1e-12)
