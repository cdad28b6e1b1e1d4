"""planner.online.scalar: the scalar twins equal the batched kinematics.transforms functions."""

import math

import numpy as np
import pytest

from kinematics.errors import UnreachableError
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


def test_compiled_serial_check_equals_the_reference(cell):
    # SafetySupervisor.check_serial (IK + limits + wrist + rates in one numba call) against its Python
    # reference: the same verdict on every target, the same joints up to the last bits of math.hypot; targets
    # from random joints near the last command (passes, rate failures), near J5 = 0 (wrist), beyond the
    # limits, out of reach and not rigid
    pytest.importorskip("numba")
    from planner.online.supervisor import SafetySupervisor

    sup = SafetySupervisor(cell, 0.008)
    robot = cell.robot
    r = np.random.default_rng(5)
    seen = set()
    for i in range(1500):
        q_last = robot.random_q(1, r)[0]
        step = r.choice([1e-4, 3e-3, 2e-2, 0.3])
        q = q_last + r.normal(size=6) * step
        if i % 5 == 0:
            J = robot.controller_from_dh(q)
            J[4] = r.normal() * 0.05                        # near the wrist zone
            q = robot.dh_from_controller(J)
        T = robot.fk(q)
        if i % 17 == 0:
            T[0, 3] += 3.0                                  # out of reach
        if i % 23 == 0:
            T[0, 0] += 0.01                                 # not rigid
        sup.q[:] = q_last
        sup.J[:] = robot.controller_from_dh(q_last)
        cycles = int(r.integers(1, 3))
        fast = sup.check_serial(T, cycles)
        ref = sup.check_serial_reference(T, cycles)
        seen.add(ref[0])
        assert fast[0] == ref[0], i
        if ref[1] is not None:
            assert np.abs(fast[1] - ref[1]).max() < 1e-12, i
            assert np.abs(robot.fk(fast[1]) - T).max() < 1e-9, i
    assert {"", "serial_unreachable", "joint_limit", "wrist", "joint_rate"} <= seen


def test_supervisor_plan_checks_equal_the_per_cycle_check(cell, wrist_dip_plan):
    # the pose-only platform checks precomputed per plan sample give what check_platform computes at that
    # pose (cranks bitwise), for a last command near and far from it (the rate check stays per cycle)
    from planner.online.supervisor import SafetySupervisor

    sup = SafetySupervisor(cell, 0.008)
    poses = np.array(wrist_dip_plan.pose[::40])
    poses[1] += [0.3, 0.0, 0.0, 0.0, 0.0, 0.0]             # out of reach
    poses[2, 2] += 0.03                                      # out of reach the other way
    sup.plan_platform(poses)
    seen = set()
    for k in range(len(poses)):
        for last in (poses[k], poses[0]):
            sup.reset(wrist_dip_plan.q[0], poses[0])
            try:
                sup.theta[:] = cell.platform.ik(last)
            except UnreachableError:
                pass
            a, b = sup.check_platform_plan(k, 1), sup.check_platform(poses[k], 1)
            seen.add(b[0])
            assert a[0] == b[0]
            assert (a[1] is None and b[1] is None) or np.array_equal(a[1], b[1])
    assert {"", "platform_unreachable"} <= seen


def test_cell_margins_evaluate_into_equals_evaluate(cell):
    pytest.importorskip("numba")
    from constraints.cell_margins import CellMargins

    cm = CellMargins(cell, backend="numba")
    value, grad = np.empty(cm.size), cm.gradient_template()
    for _ in range(50):
        pose = np.asarray(cell.pose_home) + rng.normal(size=6) * 0.005
        x = np.r_[cell.robot.random_q(1, rng)[0], pose, 0.1]
        m = cm.evaluate(x)
        assert cm.evaluate_into(x, value, grad) == 0
        assert np.array_equal(value, m.value) and np.array_equal(grad, m.gradient)
    far = x.copy()
    far[6] += 1.0
    assert cm.evaluate_into(far, value, grad) > 0


def test_plan_data_frames_are_the_per_cycle_ones(cell, wrist_dip_plan):
    from planner.online.policy import PlanData

    d = PlanData.build(cell, wrist_dip_plan)
    assert np.allclose(d.T_platform_top, T_from_pose(wrist_dip_plan.pose), atol=1e-15)
    assert np.allclose(d.T_world_top, np.asarray(cell.T_world_platform) @ T_from_pose(wrist_dip_plan.pose),
                       atol=1e-14)
    out = np.empty((4, 4))
    for k in (0, wrist_dip_plan.n // 2, wrist_dip_plan.n - 1):
        assert np.array_equal(d.T_platform_top[k], T_from_pose_into(wrist_dip_plan.pose[k], out))


def test_compiled_pose_algebra_is_the_python_path():
    # PoseAlgebra.compose / relative with T(a) given go through numba kernels (CPython's hypot, numpy's
    # products as FMA chains); bitwise the Python twins wherever numpy's 4x4 products are FMA chains (this
    # machine), within rounding elsewhere; compose(a, relative(a, b)) = b (an identity, independent check)
    pytest.importorskip("numba")
    from planner.online.scalar import PoseAlgebra

    fast, ref = PoseAlgebra(), PoseAlgebra(compiled=False)
    exact = 0
    for _ in range(3000):
        a = np.r_[rng.normal(size=3) * 0.5, rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)]
        o = rng.normal(size=6) * 1e-2 * 10 ** rng.uniform(-6, 0)
        Ta = T_from_pose_into(a, np.empty((4, 4)))
        c1, c2 = fast.compose(a, o, np.empty(6), T_a=Ta), ref.compose(a, o, np.empty(6), T_a=Ta)
        Tb1, Tb2 = np.empty((4, 4)), np.empty((4, 4))
        r1 = fast.relative(a, c1, np.empty(6), T_b=Tb1, T_a=Ta)
        r2 = ref.relative(a, c1, np.empty(6), T_b=Tb2, T_a=Ta)
        assert np.abs(c1 - c2).max() < 1e-14 and np.abs(r1 - r2).max() < 1e-14
        assert np.abs(r1 - o).max() < 1e-12
        exact += bool(np.array_equal(c1, c2) and np.array_equal(r1, r2) and np.array_equal(Tb1, Tb2))
    A, B = rng.normal(size=(4, 4)), rng.normal(size=(4, 4))
    C = np.empty((4, 4))
    import planner.online.compensation as cm

    cm._mm(A, B, C, 4)
    if np.array_equal(C, A @ B):
        assert exact == 3000


def test_compiled_hypot_is_cpythons():
    pytest.importorskip("numba")
    import numba

    from planner.online import scalar

    scalar._pose_kernels()
    h = scalar._hyp
    x = rng.normal(size=(20000, 2)) * 10.0 ** rng.uniform(-8, 4, (20000, 2))
    x = np.r_[x, [[0.0, 0.0], [0.0, -3.0], [5e-324, 1e-310], [np.inf, 1.0], [1e308, 1e308]]]
    assert isinstance(h, numba.core.registry.CPUDispatcher)
    for a, b in x.tolist():
        assert h(a, b) == math.hypot(a, b), (a, b)
