"""planner.online.compensation: Eq. 6-45/6-46, 6-47/6-48 (erratum) and the platform pose estimator."""


import numpy as np
import pytest

from kinematics.errors import InvalidInputError
from kinematics.transforms import T_from_pose, inv_T, make_T, pose_error, so3_exp
from planner.online import (
    CompensationPose,
    PlanData,
    PlatformPoseEstimator,
    compensation_constant,
    compensation_planned,
)
from planner.simulate import nearest_ik

rng = np.random.default_rng(11)


def _rand_T(scale=0.1):
    return make_T(so3_exp(rng.normal(size=3) * 0.3), rng.normal(size=3) * scale)


def test_eq_6_46_keeps_the_relation():
    T_p, T_s, T_po = _rand_T(), _rand_T(), _rand_T()
    T_cs = compensation_constant(T_po, T_p, T_s)
    # the serial tool frame seen from the moved platform equals the old relation
    assert np.allclose(inv_T(T_po) @ T_cs, inv_T(T_p) @ T_s, atol=1e-12)


def test_eq_6_48_with_a_planned_change():
    T_p, T_po = _rand_T(), _rand_T()
    psi_prev, psi = _rand_T(), _rand_T()
    T_s = T_p @ psi_prev
    dT = inv_T(psi_prev) @ psi
    T_cs = compensation_planned(T_po, T_p, T_s, dT)
    assert np.allclose(inv_T(T_po) @ T_cs, psi, atol=1e-12)
    # the printed form (dT also between T_po and T_p^-1) does not keep it
    printed = T_po @ dT @ inv_T(T_p) @ T_s @ dT
    assert not np.allclose(inv_T(T_po) @ printed, psi, atol=1e-6)


@pytest.fixture(scope="module")
def setup(cell, wrist_dip_plan):
    return cell, wrist_dip_plan, PlanData.build(cell, wrist_dip_plan)


def test_compensated_flange_target_keeps_the_roller_on_the_plan(setup):
    cell, plan, data = setup
    comp = CompensationPose(cell, data)
    for k in (0, 400, 900, plan.n - 1):
        for _ in range(3):
            offset = np.r_[rng.uniform(-0.01, 0.01, 3), rng.uniform(-0.05, 0.05, 3)]
            pose = cell.pose_home + offset
            phi = rng.uniform(-0.5, 0.5)
            T_rf = comp.flange_target(k, cell.T_world_platform @ T_from_pose(pose), phi)
            q = nearest_ik(cell.robot, T_rf, plan.q[k])
            err = pose_error(cell.roller_in_mandrel(q, pose, phi), plan.T_mandrel_roller[k])
            assert np.abs(err).max() < 1e-10


def test_estimator_is_the_delayed_command_without_frames(setup):
    cell, _, _ = setup
    est = PlatformPoseEstimator(cell.T_world_platform, 0.008, delay=1)
    est.reset(cell.pose_home, 0)
    Ts = [cell.T_world_platform @ T_from_pose(cell.pose_home + np.r_[0, 0, 0, 0, 0.001 * k, 0])
          for k in range(10)]
    out = np.eye(4)
    for k, T in enumerate(Ts):
        est.push_command(k, T)
        assert np.allclose(est.estimate(k + 1, out), T)


def test_estimator_bias_converges_and_gates_outliers(setup):
    cell, _, _ = setup
    est = PlatformPoseEstimator(cell.T_world_platform, 0.008, delay=1)
    est.reset(cell.pose_home, 0)
    T_cmd = cell.T_world_platform @ T_from_pose(cell.pose_home)
    bias = make_T(so3_exp([0.0, 0.001, 0.0]), [2e-4, -1e-4, 3e-4])
    out = np.eye(4)
    for k in range(1, 200):
        est.push_command(k, T_cmd)
        T_true = make_T(bias[:3, :3] @ T_cmd[:3, :3], T_cmd[:3, 3] + bias[:3, 3])   # world-frame bias
        assert est.feed(T_true, (k - 1) * 0.008, k)
    assert np.abs(pose_error(est.estimate(200, out), T_true)).max() < 1e-9
    # an outlier frame (5 mm off) is rejected and does not move the estimate
    before = est.estimate(200, np.eye(4)).copy()
    bad = T_true.copy()
    bad[:3, 3] += 5e-3
    est.push_command(200, T_cmd)
    assert not est.feed(bad, 199 * 0.008, 200)
    assert not est.feed(T_true, 199 * 0.008, 200)           # the same stamp again (duplicate)
    assert not est.feed(T_true, 1e3, 200)                   # a frame from the future
    assert not est.feed(np.full((4, 4), np.nan), 199.5 * 0.008, 200)
    assert np.array_equal(est.estimate(200, np.eye(4)), before)


def test_estimator_rejects_bad_settings(setup):
    cell, _, _ = setup
    with pytest.raises(InvalidInputError, match="prior_std"):
        PlatformPoseEstimator(cell.T_world_platform, 0.008, prior_std=(0.0, 0.01))
    with pytest.raises(InvalidInputError, match="history"):
        PlatformPoseEstimator(cell.T_world_platform, 0.008, delay=1, history=4)


def test_estimator_history_takes_the_nearest_older_command_and_reacquires(setup):
    """A cycle without a command (missed) is modelled by the nearest older command, not the oldest; a model
    error far beyond the prior (40 mm) is rejected frame by frame, then re-acquired from agreeing frames."""
    cell, _, _ = setup
    est = PlatformPoseEstimator(cell.T_world_platform, 0.008, delay=1)
    est.reset(cell.pose_home, 0)
    Ts = [cell.T_world_platform @ T_from_pose(cell.pose_home + np.r_[0.001 * k, 0, 0, 0, 0, 0])
          for k in range(12)]
    for k in range(12):
        if k != 6:
            est.push_command(k, Ts[k])
    assert np.array_equal(est.model(7), Ts[5])          # command 6 missing: the one of cycle 5
    assert np.array_equal(est.model(8), Ts[7])
    T_cmd = Ts[11]
    for k in range(12, 40):
        est.push_command(k, T_cmd)
    bias = np.r_[0.04, 0.0, 0.0]                      # 8 prior stds: d^2 = 64 > the 22.5 gate
    seen = []
    for k in range(13, 40, 3):
        T = T_cmd.copy()
        T[:3, 3] += bias
        seen.append(est.feed(T, (k - 1) * 0.008, k))
    assert seen[0] is False and est.reacquired == 1 and any(seen)
    assert np.allclose(est.bias[:3], bias, atol=1e-6)
    out = np.eye(4)
    for k in range(40, 1000):               # the applied bias ramps (0.05 mm a cycle) to the learnt one
        est.push_command(k, T_cmd)
        est.estimate(k, out)
    assert np.allclose(out[:3, 3], T_cmd[:3, 3] + bias, atol=1e-6)


def test_compiled_flange_target_is_the_python_path(cell, wrist_dip_plan):
    # CompensationPose.flange_target_model (one numba call: the platform bias, Eq. 6-45, the serial bias,
    # the command's pose error) against the Python path it replaces (estimate, flange_target,
    # pose_error_into), for no bias, translation-only and rotating biases: bitwise equal here (numpy's 4x4
    # products are FMA chains in k order on this machine; elsewhere equal to rounding), and the target keeps
    # the roller on psi(k) (the relation itself, an independent check)
    pytest.importorskip("numba")
    from planner.online.compensation import CompensationPose, PlatformPoseEstimator
    from planner.online.policy import PlanData
    from planner.online.scalar import pose_error_into

    data = PlanData.build(cell, wrist_dip_plan)
    comp = CompensationPose(cell, data)
    r = np.random.default_rng(8)
    exact = 0
    for i in range(60):
        est = PlatformPoseEstimator(cell.T_world_platform, 0.008, T_world_robot=cell.T_world_robot)
        k = int(r.integers(1, wrist_dip_plan.n - 1))
        Tm = np.asarray(cell.T_world_platform) @ T_from_pose(wrist_dip_plan.pose[k] + r.normal(size=6) * 1e-3)
        for e, kind in ((est, i % 3), (est.serial, (i // 3) % 3)):
            e.bias[:] = 0.0
            if kind >= 1:
                e.bias[:3] = r.normal(size=3) * 1e-3
            if kind == 2:
                e.bias[3:] = r.normal(size=3) * 1e-3
            e.advance(1000)                          # ramp the applied bias to the learnt one
            e.advance(10**6)
        phi = float(wrist_dip_plan.phi[k]) + r.normal() * 1e-3
        T_plan = data.T_robot_flange[k]
        corr = np.empty(6)
        fast = comp.flange_target_model(k, Tm, est, phi, est.serial, T_plan, corr)
        ref = comp.flange_target(k, est.apply_bias(Tm, np.empty((4, 4))), phi, est.serial)
        ref_corr = pose_error_into(T_plan, ref, np.empty(6))
        assert np.abs(fast - ref).max() < 1e-14 and np.abs(corr - ref_corr).max() < 1e-14, i
        exact += bool(np.array_equal(fast, ref) and np.array_equal(corr, ref_corr))
        # the roller lands on psi(k) on the mandrel of the estimated top (Eq. 6-45), serial bias removed
        T_wt = est.apply_bias(Tm, np.empty((4, 4)))
        Rz = np.eye(4)
        Rz[:2, :2] = [[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]]
        T_wm = T_wt @ Rz @ cell.T_top_mandrel
        roller = est.serial.apply_bias(fast @ np.asarray(cell.T_flange_roller), np.empty((4, 4)))
        e6 = pose_error(T_wm @ wrist_dip_plan.T_mandrel_roller[k], np.asarray(cell.T_world_robot) @ roller)
        assert np.abs(e6).max() < 1e-12
    # bitwise wherever numpy's 4x4 products are the kernel's FMA chains (this machine's OpenBLAS: yes)
    import planner.online.compensation as cm

    A, B, C = r.normal(size=(4, 4)), r.normal(size=(4, 4)), np.empty((4, 4))
    cm._mm(A, B, C, 4)
    assert np.abs(C - A @ B).max() < 1e-14
    if np.array_equal(C, A @ B):
        assert exact == 60


def test_compiled_advance_is_the_python_advance():
    """``ToolFrameEstimator.advance`` (compiled) against ``advance_reference`` (lists) on twin estimators:
    the applied bias ramped towards learnt biases of both signs, clipped and not, with and without a rotation,
    the already-reached and the not-later cycles: the whole bias buffer bitwise equal after every call."""
    from planner.online.compensation import ToolFrameEstimator, _advance_fast

    if _advance_fast() is None:
        pytest.skip("numba not installed")
    r = np.random.default_rng(5)
    a, b = ToolFrameEstimator(0.008), ToolFrameEstimator(0.008)
    k = 0
    for trial in range(60):
        learnt = r.normal(size=6) * (1e-3 if trial % 3 else 1e-7)
        if trial % 5 == 0:
            learnt[3:] = 0.0                                   # translation only: no rotation
        a.bias[:] = b.bias[:] = learnt
        for _ in range(int(r.integers(1, 8))):
            k += int(r.integers(-1, 30))                       # repeats and steps back included
            a.advance(k)
            b.advance_reference(k)
            assert np.array_equal(a._E, b._E), (trial, k)
    a.advance(k + 10**6)
    b.advance_reference(k + 10**6)
    assert np.array_equal(a._E, b._E)
    assert a._k_applied == k + 10**6 and np.array_equal(a.applied, a.bias)   # the ramp reaches its target
    assert np.allclose(a._Rb, so3_exp(a.applied[3:]), atol=1e-15)
