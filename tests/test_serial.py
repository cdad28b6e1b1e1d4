import numpy as np
import pinocchio as pin
import pytest

from kinematics import InvalidInputError, UnreachableError
from kinematics.serial import denso_vp6242g, fanuc_m20ia, wrap_angle
from kinematics.serial_casadi import serial_fk_function

ROBOTS = [fanuc_m20ia(), denso_vp6242g()]
IDS = [r.name for r in ROBOTS]


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_ik_all_every_branch_reproduces_the_pose_and_contains_q(robot):
    rng = np.random.default_rng(1)
    q = robot.random_q(10_000, rng)
    T = robot.fk(q)
    Q, ok = robot.ik_all(T)
    assert Q.shape == (10_000, 8, 6) and ok.shape == (10_000, 8)
    assert ok.all(axis=1).mean() > 0.5  # the arm's branches exist for most poses
    Tq = robot.fk(Q)
    pos_err = np.linalg.norm(Tq[..., :3, 3] - T[:, None, :3, 3], axis=-1)
    rot_err = np.abs(Tq[..., :3, :3] - T[:, None, :3, :3]).max(axis=(-1, -2))
    assert pos_err[ok].max() <= 1e-9
    assert rot_err[ok].max() <= 1e-9
    d = np.abs(wrap_angle(Q - q[:, None])).max(axis=-1)
    assert np.where(ok, d, np.inf).min(axis=1).max() < 1e-8


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_ik_near_returns_the_generating_vector_batched_and_single(robot):
    rng = np.random.default_rng(2)
    q = robot.random_q(2000, rng)
    T = robot.fk(q)
    np.testing.assert_allclose(robot.ik(T, near=q), q, atol=1e-8)
    single = np.array([robot.ik(T[i], near=q[i]) for i in range(300)])
    np.testing.assert_allclose(single, q[:300], atol=1e-8)
    # the scalar single-pose path chooses exactly as the batched one from another seed
    np.testing.assert_allclose(np.array([robot.ik(T[i]) for i in range(200)]), robot.ik(T[:200]), atol=1e-10)


def test_ik_on_the_wrist_singularity_keeps_theta4():
    robot = fanuc_m20ia()
    q = np.deg2rad([10.0, -70.0, 20.0, 35.0, 0.0, 40.0])
    near = q.copy()
    near[3] += 0.2
    qi = robot.ik(robot.fk(q), near=near)
    assert qi[3] == pytest.approx(near[3])
    np.testing.assert_allclose(robot.fk(qi), robot.fk(q), atol=1e-12)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_jacobian_against_central_differences(robot):
    rng = np.random.default_rng(3)
    for q in robot.random_q(20, rng):
        J = robot.jacobian(q)
        h = 1e-6
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = h
            Tp, Tm = robot.fk(q + dq), robot.fk(q - dq)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ robot.fk(q)[:3, :3].T
            np.testing.assert_allclose(J[:3, k], v, atol=1e-8)
            np.testing.assert_allclose(J[3:, k], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_pinocchio_model_equals_own_fk_and_jacobian(robot):
    model = robot.pinocchio_model()
    data = model.createData()
    fid = model.getFrameId("flange")
    rng = np.random.default_rng(4)
    for q in robot.random_q(200, rng):
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(data.oMf[fid].homogeneous, robot.fk(q), atol=1e-12)
        Jp = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(Jp, robot.jacobian(q), atol=1e-12)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_casadi_fk_twin_equals_numeric(robot):
    f = serial_fk_function(robot.params)
    rng = np.random.default_rng(5)
    for q in robot.random_q(100, rng):
        np.testing.assert_allclose(np.array(f(q)), robot.fk(q), atol=1e-12)


def test_fanuc_controller_convention():
    robot = fanuc_m20ia()
    # controller zero: upper arm vertical, forearm horizontal pointing +x, flange z along +x
    T = robot.fk(robot.dh_from_controller(np.zeros(6)))
    np.testing.assert_allclose(T[:3, 3], [0.150 + 0.835 + 0.100, 0.0, 0.525 + 0.790 + 0.250], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)
    # J2/J3 coupling: moving J2 alone keeps the forearm's direction (parallelogram-like convention)
    J = np.deg2rad([0, 30.0, 0, 0, 0, 0])
    F0 = robot.frames(robot.dh_from_controller(np.zeros(6)))
    F1 = robot.frames(robot.dh_from_controller(J))
    np.testing.assert_allclose(F1[3, :3, :3], F0[3, :3, :3], atol=1e-12)
    # J3 positive raises the forearm: the wrist centre goes up
    J3 = np.deg2rad([0, 0, 20.0, 0, 0, 0])
    assert robot.wrist_center(robot.dh_from_controller(J3))[2] > F0[3, 2, 3]
    # J2 positive leans the upper arm forward
    assert F1[2, 0, 3] > F0[2, 0, 3]
    rng = np.random.default_rng(6)
    q = rng.normal(size=(50, 6))
    np.testing.assert_allclose(robot.dh_from_controller(robot.controller_from_dh(q)), q, atol=1e-14)


def test_limits_are_table_4_1_in_controller_convention():
    robot = fanuc_m20ia()
    np.testing.assert_allclose(np.rad2deg(robot.limits.lower), [-170, -100, -60, -200, -120, -270])
    np.testing.assert_allclose(np.rad2deg(robot.limits.upper), [170, 125, 250, 200, 120, 270])
    J = np.deg2rad([0, 0, 0, 0, 119.0, 0])
    assert robot.within_limits(robot.dh_from_controller(J))
    J[4] = np.deg2rad(121.0)
    assert not robot.within_limits(robot.dh_from_controller(J))


def test_ik_errors_are_typed_and_say_why():
    robot = fanuc_m20ia()
    T = robot.fk(robot.home)
    far = T.copy()
    far[0, 3] = 5.0
    with pytest.raises(UnreachableError) as e:
        robot.ik(far)
    assert e.value.reason == "out_of_reach"
    batch = np.stack([T, far])
    with pytest.raises(UnreachableError) as e:
        robot.ik(batch)
    assert e.value.index == 1
    # reachable, but no branch fits the limits shrunk by 100 deg
    q = robot.dh_from_controller(np.deg2rad([0, 0, 0, 0, 90.0, 0]))
    robot.ik(robot.fk(q))
    with pytest.raises(UnreachableError) as e:
        robot.ik(robot.fk(q), margin=np.deg2rad(100.0))
    assert e.value.reason == "outside_limits"
    for bad, msg in [(np.eye(3), "shape"), (np.full((4, 4), np.inf), "non-finite"),
                     (np.diag([2.0, 1, 1, 1]), "orthonormal")]:
        with pytest.raises(InvalidInputError, match=msg):
            robot.ik(bad)
    with pytest.raises(InvalidInputError, match="q"):
        robot.fk(np.zeros(5))
    with pytest.raises(InvalidInputError, match="non-finite"):
        robot.fk([0, 0, np.nan, 0, 0, 0])
