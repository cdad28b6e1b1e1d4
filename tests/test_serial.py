from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from kinematics import InvalidInputError, UnreachableError
from kinematics.params import serial_params
from kinematics.serial import SerialRobot, denso_vp6242g, fanuc_m20ia, wrap_angle
from kinematics.serial_casadi import serial_fk_function

ROBOTS = [fanuc_m20ia(), denso_vp6242g()]
IDS = [r.name for r in ROBOTS]


def _fanuc_with_limits(lower_deg: dict[int, float], upper_deg: dict[int, float]) -> SerialRobot:
    """The Fanuc with some controller limits replaced ({row: deg}): not the machine, a case for the rule."""
    p = serial_params("fanuc_m20ia")
    lo, hi = p.limits.lower.copy(), p.limits.upper.copy()
    for i, v in lower_deg.items():
        lo[i] = np.deg2rad(v)
    for i, v in upper_deg.items():
        hi[i] = np.deg2rad(v)
    return SerialRobot(replace(p, limits=replace(p.limits, lower=lo, upper=hi)))


# J2 over 450°, J3 over 720°: two and three turns of the coupled rows fit (up to 6 combinations of the block)
FANUC_WIDE = _fanuc_with_limits({1: -200.0, 2: -300.0}, {1: 250.0, 2: 420.0})
CHOICE = ROBOTS + [FANUC_WIDE]
CHOICE_IDS = IDS + ["fanuc_wide_j2_j3"]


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
def test_ik_reproduces_the_pose_at_and_near_both_wrist_singularities(robot):
    # θ5 = 0 and θ5 = π, exactly and within 1e-12..1e-5 of them (and across the 1e-6 switch to the wrist's
    # θ4 ± θ6): every branch of ik_all, ik without limits, the reference and the compiled ik_nearest give a
    # q whose pose in pinocchio's FK (independent of the code under test) is the target. Before, θ5 = π gave
    # poses up to 1.8 m off and θ5 = 1e-12 up to 8e-5 m.
    rng = np.random.default_rng(5)
    model = robot.pinocchio_model()
    data = model.createData()
    fid = model.getFrameId("flange")

    def pose_error(q, T):
        pin.framesForwardKinematics(model, data, np.asarray(q, float))
        return np.abs(data.oMf[fid].homogeneous - T).max()

    th5_geo = [0.0, np.pi, -np.pi]
    off = robot.params.theta_offset[4]
    for base in th5_geo:
        for d in (0.0, 1e-12, -1e-12, 1e-9, 1e-7, 9e-7, 1.1e-6, 1e-5):
            for _ in range(6):
                q = rng.uniform(-1.0, 1.0, 6)
                q[4] = base + d - off
                T = robot.fk(q)
                Q, ok = robot.ik_all(T)
                assert ok.any()
                assert max(pose_error(Q[j], T) for j in range(8) if ok[j]) < 1e-9, (base, d)
                assert pose_error(robot.ik(T, near=q, apply_limits=False), T) < 1e-9, (base, d)
                assert pose_error(robot.ik_nearest_reference(T, q), T) < 1e-9, (base, d)
                assert pose_error(robot.ik_nearest(np.ascontiguousarray(T), q.copy()), T) < 1e-9, (base, d)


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


def _outcome(fn, *args, **kwargs):
    """The result of ``fn(*args, **kwargs)`` or the reason of the UnreachableError it raises."""
    try:
        return fn(*args, **kwargs)
    except UnreachableError as e:
        return e.reason


@pytest.mark.parametrize("robot", CHOICE, ids=CHOICE_IDS)
def test_single_pose_ik_chooses_exactly_as_the_batched_rule_on_hard_cases(robot):
    # the one-pose path (_ik_one + _select_one, pure math) against the numpy path (batch of one pose):
    # wrist-singular poses, theta4 = 0 (branch joints at ±π), unreachable poses, far-away `near` (unwrapping
    # and 2π shifts), margins as a float and per joint, and apply_limits off
    rng = np.random.default_rng(8)
    n = 900
    q = robot.random_q(n, rng)
    q[::7, 4] = 0.0
    q[::13, 3] = 0.0
    T = robot.fk(q)
    T[::11, 0, 3] += rng.uniform(0.0, 3.0, size=T[::11, 0, 3].shape)
    near = robot.random_q(n, rng) + rng.uniform(-1, 1, (n, 6)) * np.pi * rng.integers(0, 3, (n, 1))
    near[n // 2:] = q[n // 2:] + 0.3 * rng.normal(size=(n - n // 2, 6))
    margins = [0.0, np.deg2rad(5.0), np.deg2rad([1.0, 2, 3, 40, 5, 60])]
    seen, unwrapped = set(), 0
    for i in range(n):
        margin, limits = margins[i % 3], i % 5 != 0
        one = _outcome(robot.ik, T[i], near=near[i], margin=margin, apply_limits=limits)
        batched = _outcome(robot.ik, T[i:i + 1], near=near[i:i + 1], margin=margin, apply_limits=limits)
        if isinstance(one, str) or isinstance(batched, str):
            assert one == batched, i
            seen.add(one)
            continue
        seen.add("ok")
        np.testing.assert_allclose(one, batched[0], atol=1e-10, err_msg=f"pose {i}")
        np.testing.assert_allclose(robot.fk(one), T[i], atol=1e-9)
        if limits:
            assert robot.within_limits(one, margin)
        unwrapped += bool(np.any(np.abs(one) > np.pi))
    assert seen == {"ok", "out_of_reach", "outside_limits"}
    assert unwrapped > 0


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_ik_all_keeps_any_batch_shape_across_blocks(robot):
    rng = np.random.default_rng(9)
    T = robot.fk(robot.random_q(2 * 1024 + 6, rng))  # more than one block, the last one partial
    Q, ok = robot.ik_all(T)
    Qn, okn = robot.ik_all(T.reshape(2, 1027, 4, 4))
    np.testing.assert_array_equal(Qn.reshape(Q.shape), Q)
    np.testing.assert_array_equal(okn.reshape(ok.shape), ok)
    for i in (0, 1023, 1024, 2053):
        Qi, oki = robot.ik_all(T[i])
        assert Qi.shape == (8, 6) and oki.shape == (8,)
        np.testing.assert_allclose(Qi, Q[i], atol=1e-12)
        np.testing.assert_array_equal(oki, ok[i])
    Q0, ok0 = robot.ik_all(T[:0])
    assert Q0.shape == (0, 8, 6) and ok0.shape == (0, 8)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_fk_frames_jacobian_of_one_q_equal_the_batched_rows(robot):
    rng = np.random.default_rng(10)
    q = robot.random_q(60, rng).reshape(3, 20, 6)
    for f in (robot.fk, robot.frames, robot.jacobian):
        batched = f(q)
        for i, j in [(0, 0), (1, 7), (2, 19)]:
            np.testing.assert_allclose(f(q[i, j]), batched[i, j], rtol=0, atol=1e-12)


def test_single_and_batched_pose_validation_agree_near_the_tolerance():
    # the single-pose validator (pure math) and the batched one accept and reject the same matrices
    robot = fanuc_m20ia()
    T = robot.fk(robot.home + 0.3)
    cases = []
    for eps in (0.4e-6, 0.9e-6, 1.1e-6, 3e-6):
        scaled = T.copy()
        scaled[:3, :3] *= 1.0 + eps  # |R^T R - I| = 2 eps
        skew = T.copy()
        skew[:3, 0] += eps * T[:3, 1]  # |x . y| = eps
        row = T.copy()
        row[3, 2] = eps
        cases += [scaled, skew, row]
    for bad_value in (np.nan, np.inf):
        for k in [(0, 3), (1, 1), (3, 3)]:
            bad = T.copy()
            bad[k] = bad_value
            cases.append(bad)
    rejected = 0
    for case in cases:
        try:
            robot.ik(case)
            one = "accepted"
        except InvalidInputError as e:
            one = str(e).split(":")[1].split()[0]
        try:
            robot.ik(case[None])
            batched = "accepted"
        except InvalidInputError as e:
            batched = str(e).split(":")[1].split()[0]
        assert one == batched
        rejected += one != "accepted"
    assert 0 < rejected < len(cases)


def test_ik_tie_between_branches_is_broken_alike_single_and_batched():
    # a wrist-singular pose whose branches 1 (after a 2π shift of θ3) and 2 lie at the same Σ|q - near| up to
    # rounding (5e-15 apart): the two paths once chose differently; ties now go to the lower branch index
    robot = fanuc_m20ia()
    q = np.array([-0.3795174908614176, -2.606249545752229, -1.3130327201041374, 2.375594801323434, 0.0,
                  -3.3821594552209397])
    near = np.array([1.819816770199865, -1.535204485131715, -3.3647442702497385, -2.6041677918737602,
                     1.3454717317096798, -2.24873102233603])
    T = robot.fk(q)
    one, batched = robot.ik(T, near=near), robot.ik(T[None], near=near[None])[0]
    np.testing.assert_allclose(one, batched, atol=1e-10)
    np.testing.assert_allclose(robot.fk(one), T, atol=1e-9)
    Q, _ = robot.ik_all(T)
    dist = np.abs(wrap_angle(Q - one)).max(axis=1)
    assert np.argmin(dist) == 1 and dist[1] < 1e-9  # the lower of the two tied branches


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_scalar_ik_twin_equals_ik_all_branch_by_branch(robot):
    rng = np.random.default_rng(11)
    q = robot.random_q(400, rng)
    q[::5, 4] = 0.0  # wrist singular
    T = robot.fk(q)
    T[::4, 2, 3] += 2.0  # out of reach
    Q, ok = robot.ik_all(T)
    near = robot.random_q(len(T), rng)
    # one pose goes through the pure-math twin of ik_all, a batch of one through ik_all itself
    for i in range(len(T)):
        if not ok[i].any():
            with pytest.raises(UnreachableError):
                robot.ik(T[i], near=near[i], apply_limits=False)
            continue
        for b in np.flatnonzero(ok[i]):    # every branch ik_all finds, the twin finds (nearest to itself)
            assert np.abs(wrap_angle(robot.ik(T[i], near=Q[i, b], apply_limits=False) - Q[i, b])).max() < 1e-9
        one = robot.ik(T[i], near=near[i], apply_limits=False)
        assert np.abs(one - robot.ik(T[i][None], near=near[i], apply_limits=False)[0]).max() < 1e-9
    assert 0 < ok.any(axis=1).mean() < 1


@pytest.mark.parametrize("robot", CHOICE, ids=CHOICE_IDS)
def test_ik_nearest_is_ik_without_limits(robot):
    # the supervisor's fast path (one shoulder group when the other cannot win) returns exactly ik(...,
    # apply_limits=False): wrist-singular poses, unreachable poses, near far away and near the pose, and
    # near on the shoulder's other side (both groups solved)
    rng = np.random.default_rng(21)
    n = 600
    q = robot.random_q(n, rng)
    q[::7, 4] = 0.0
    T = robot.fk(q)
    T[::11, 0, 3] += rng.uniform(0.0, 3.0, size=T[::11, 0, 3].shape)
    near = robot.random_q(n, rng) + rng.uniform(-1, 1, (n, 6)) * np.pi * rng.integers(0, 3, (n, 1))
    near[n // 2:] = q[n // 2:] + 1e-3 * rng.normal(size=(n - n // 2, 6))
    near[::9, 0] += np.pi
    seen = set()
    for i in range(n):
        fast = _outcome(robot.ik_nearest_reference, T[i], near[i])
        ref = _outcome(robot.ik, T[i], near=near[i], apply_limits=False)
        seen.add(fast if isinstance(fast, str) else "ok")
        if isinstance(fast, str) or isinstance(ref, str):
            assert fast == ref, i
        else:
            assert np.array_equal(fast, ref), i
    assert seen == {"ok", "out_of_reach"}


@pytest.mark.parametrize("robot", CHOICE, ids=CHOICE_IDS)
def test_compiled_ik_nearest_equals_the_reference_and_pinocchio(robot):
    # the numba kernel of ik_nearest: the same branch and errors as the pure-Python reference, the same
    # values up to the last bits of math.hypot (numba's is the C library's); its q reproduces the pose in
    # pinocchio's FK (an oracle independent of both)
    pytest.importorskip("numba")
    rng = np.random.default_rng(23)
    n = 500
    q = robot.random_q(n, rng)
    q[::7, 4] = 0.0
    T = robot.fk(q)
    T[::11, 0, 3] += rng.uniform(0.0, 3.0, size=T[::11, 0, 3].shape)
    near = robot.random_q(n, rng) + rng.uniform(-1, 1, (n, 6)) * np.pi * rng.integers(0, 3, (n, 1))
    near[n // 2:] = q[n // 2:] + 1e-3 * rng.normal(size=(n - n // 2, 6))
    near[::9, 0] += np.pi
    model = robot.pinocchio_model()
    data = model.createData()
    fid = model.getFrameId("flange")
    exact = 0
    for i in range(n):
        fast = _outcome(robot.ik_nearest, np.ascontiguousarray(T[i]), near[i].copy())
        ref = _outcome(robot.ik_nearest_reference, T[i], near[i])
        if isinstance(fast, str) or isinstance(ref, str):
            assert fast == ref, i
            continue
        assert np.abs(fast - ref).max() < 1e-12, i
        exact += bool(np.array_equal(fast, ref))
        pin.framesForwardKinematics(model, data, fast)
        assert np.abs(data.oMf[fid].homogeneous - T[i]).max() < 1e-9, i
    assert exact > n // 2          # the values differ only where hypot's last bit does
    # non-rigid and non-finite targets: the reference path's errors
    bad = T[1].copy()
    bad[0, 0] += 0.1
    with pytest.raises(InvalidInputError):
        robot.ik_nearest(bad, near[1])
    bad = T[1].copy()
    bad[0, 3] = np.nan
    with pytest.raises(InvalidInputError):
        robot.ik_nearest(bad, near[1])


def test_rem2pi_is_math_remainder():
    # the kernel's remainder (numba has no math.remainder), compiled, against math.remainder itself
    numba = pytest.importorskip("numba")
    import math

    from kinematics.serial import TWO_PI, _rem2pi

    rem = numba.njit(_rem2pi)
    rng = np.random.default_rng(3)
    x = np.r_[rng.normal(size=20000) * 10.0 ** rng.uniform(-6, 4, 20000), np.arange(-40, 41) * np.pi,
              np.arange(-40, 41) * TWO_PI, np.nextafter(np.arange(-9, 10) * np.pi, np.inf),
              np.nextafter(np.arange(-9, 10) * np.pi, -np.inf), 0.0, -0.0]
    for v in x.tolist():
        assert rem(v) == math.remainder(v, TWO_PI), v


def test_ik_moves_j4_and_j6_both_by_a_turn_when_near_needs_it():
    # J4 = 199°, J6 = 269° (inside J4 ±200°, J6 ±270°; thesis Table 4-1) and `near` 185° beyond both: the
    # equivalents nearest `near` are J4 = 559°, J6 = 629°, both outside. A single 2π shift fixes one joint,
    # never both; the wrist flip and the other branches are no help either (checked below), so this pose used
    # to be rejected as "outside_limits"
    robot = fanuc_m20ia()
    J = np.deg2rad([0.0, 10.0, 20.0, 199.0, 60.0, 269.0])
    q = robot.dh_from_controller(J)
    J_near = J + np.deg2rad([0.0, 0, 0, 185.0, 0, 185.0])
    near = robot.dh_from_controller(J_near)
    T = robot.fk(q)
    Q, ok = robot.ik_all(T)
    unwrapped = near + wrap_angle(Q - near)  # (8, 6) the equivalents nearest near
    J_unwrapped = robot.controller_from_dh(unwrapped)
    b = np.argmin(np.abs(wrap_angle(Q - q)).max(axis=1))
    np.testing.assert_allclose(np.rad2deg(J_unwrapped[b, [3, 5]]), [559.0, 629.0], atol=1e-9)
    single_shifts = unwrapped[:, None, :] + np.concatenate([np.zeros((1, 6)), 2 * np.pi * np.eye(6),
                                                            -2 * np.pi * np.eye(6)])
    assert not robot.within_limits(single_shifts[ok]).any()  # no branch is fixed by a single joint's turn
    for qi in (robot.ik(T, near=near), robot.ik(T[None], near=near[None])[0]):
        np.testing.assert_allclose(robot.fk(qi), T, atol=1e-12)
        assert robot.within_limits(qi)
        np.testing.assert_allclose(qi, q, atol=1e-12)


def _best_equivalent(robot, T, near, margin):
    """Brute force: the least Σ|q - near| over every branch of ``ik_all(T)`` and every 2π-equivalent of each
    joint (k·2π, |k| <= 4: all of them inside these limits) inside the limits; ``inf`` if none is inside."""
    Q, ok = robot.ik_all(T)
    M, c = robot.limits.M, robot.limits.c
    lo, hi = robot.limits.lower + margin, robot.limits.upper - margin
    turns = 2 * np.pi * np.arange(-4, 5)
    best = np.inf
    for b in np.flatnonzero(ok):
        values = []
        for k in range(6):
            v = Q[b, k] + turns
            rows = np.flatnonzero(M[:, k])
            if len(rows) == 1 and np.count_nonzero(M[rows[0]]) == 1:  # a row of its own: filter it here
                Jk = M[rows[0], k] * v + c[rows[0]]
                v = v[(Jk >= lo[rows[0]]) & (Jk <= hi[rows[0]])]
            values.append(v)
        grid = np.stack(np.meshgrid(*values, indexing="ij"), axis=-1).reshape(-1, 6)
        grid = grid[robot.within_limits(grid, margin)]
        if len(grid):
            best = min(best, np.abs(grid - near).sum(axis=1).min())
    return best


@pytest.mark.parametrize("robot", CHOICE, ids=CHOICE_IDS)
def test_ik_returns_the_closest_equivalent_inside_the_limits(robot):
    # random poses, `near` up to three turns away on every joint (the Fanuc's coupled q2, q3 too), margins
    # that shrink J4 / J6 below or keep them above 2π. Oracle: brute-force enumeration of the k·2π shifts of
    # every joint on every branch. The wide variant has J2, J3 ranges over 2π (several turns of a coupled row
    # fit: the enumeration and its choice are exercised)
    rng = np.random.default_rng(12)
    n = 240
    q = robot.random_q(n, rng)
    T = robot.fk(q)
    near = q + rng.uniform(-1, 1, (n, 6)) * 2 * np.pi * rng.integers(0, 4, (n, 6))
    margins = [0.0, np.deg2rad([1.0, 2, 3, 25, 5, 10])]
    coupled = np.flatnonzero(np.count_nonzero(robot.limits.M, axis=0) > 1)  # joints in a row with others
    moved2 = rejected = moved_coupled = several = 0
    for g, margin in enumerate(margins):
        idx = np.arange(g, n, len(margins))
        lo, hi = robot.limits.lower + margin, robot.limits.upper - margin
        solved = []
        for i in idx:
            best = _best_equivalent(robot, T[i], near[i], margin)
            one = _outcome(robot.ik, T[i], near=near[i], margin=margin)
            if isinstance(one, str):
                assert one == "outside_limits" and best == np.inf, i
                assert _outcome(robot.ik, T[i:i + 1], near=near[i:i + 1], margin=margin) == one
                rejected += 1
                continue
            solved.append((i, one))
            np.testing.assert_allclose(robot.fk(one), T[i], atol=1e-9)
            assert robot.within_limits(one, margin)
            assert np.abs(one - near[i]).sum() <= best + 1e-9, i  # no equivalent inside is closer
            nearest = near[i] + wrap_angle(one - near[i])
            off = np.abs(one - nearest) > 1e-9
            moved2 += np.count_nonzero(off) >= 2
            moved_coupled += bool(off[coupled].any())
            J = robot.controller_from_dh(one)
            several += bool(np.any((J + 2 * np.pi <= hi) | (J - 2 * np.pi >= lo)))
        rows = np.array([i for i, _ in solved])
        batched = robot.ik(T[rows], near=near[rows], margin=margin)
        np.testing.assert_allclose(batched, np.array([s for _, s in solved]), atol=1e-10)
    # the rule was exercised: two joints off their nearest turn, the coupled ones moved (Fanuc), a row with
    # another turn inside its range (so the choice among equivalents mattered), poses rejected by the margins
    assert moved2 > 0 and several > 0 and 0 < rejected < n // 4
    assert (moved_coupled > 0) == (len(coupled) > 0)


def test_ik_turns_the_coupled_j2_j3_pair_where_no_single_joint_turn_fits():
    # J2 = 100°, J3 = 20° (inside J2 -100..125°, J3 -60..250°) and `near` a turn up on q2 and a turn down on
    # q3: the equivalent nearest `near` has J2 = 460° (outside), J3 = -(q2 + q3) - 90° = 20° (inside).
    # Turning q2 back alone also turns J3 (to 380°), turning q3 alone leaves J2 outside; the other branches
    # are no help either (checked below), so the single ±2π rule rejected this pose as "outside_limits". Both
    # coupled joints must turn: q2 by -2π, q3 by +2π
    robot = fanuc_m20ia()
    J = np.deg2rad([0.0, 100.0, 20.0, 30.0, 40.0, 50.0])
    q = robot.dh_from_controller(J)
    near = q + 2 * np.pi * np.array([0.0, 1, -1, 0, 0, 0]) + np.deg2rad([1.0, -2, 3, -1, 2, -3])
    T = robot.fk(q)
    Q, ok = robot.ik_all(T)
    unwrapped = near + wrap_angle(Q - near)  # (8, 6) the equivalents nearest near
    b = np.argmin(np.abs(wrap_angle(Q - q)).max(axis=1))
    np.testing.assert_allclose(np.rad2deg(robot.controller_from_dh(unwrapped[b])[[1, 2]]), [460.0, 20.0],
                               atol=1e-9)
    single_shifts = unwrapped[:, None, :] + np.concatenate([np.zeros((1, 6)), 2 * np.pi * np.eye(6),
                                                            -2 * np.pi * np.eye(6)])
    assert not robot.within_limits(single_shifts[ok]).any()  # no branch is fixed by one joint's turn
    for qi in (robot.ik(T, near=near), robot.ik(T[None], near=near[None])[0]):
        np.testing.assert_allclose(qi, q, atol=1e-12)
        np.testing.assert_allclose(robot.fk(qi), T, atol=1e-12)
    assert np.abs(q - near).sum() <= _best_equivalent(robot, T, near, 0.0) + 1e-9


@pytest.mark.parametrize("M_block, named", [([[1.0, 0.0], [-1.0, -2.0]], "rows J2, J3 map joints q2, q3"),
                                             ([[2.0, 0.0], [0.0, 1.0]], "rows J2 map joints q2"),
                                             ([[1.0, 0.0], [-0.5, -1.0]], "rows J2, J3 map joints q2, q3")],
                         ids=["det_-2", "geared", "fractional"])
def test_coupling_that_is_not_unimodular_is_rejected_by_name(M_block, named):
    # a 2π turn of such a controller row is not a whole number of turns of the joints
    p = serial_params("fanuc_m20ia")
    M = p.limits.M.copy()
    M[1:3, 1:3] = M_block
    with pytest.raises(InvalidInputError, match=f"controller.M: {named} .*not integer and unimodular"):
        SerialRobot(replace(p, limits=replace(p.limits, M=M)))
