import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

from constraints.singularity import (
    elbow_margin,
    elbow_trigger,
    factor_gradients,
    serial_singularity,
    shoulder_margin,
    shoulder_trigger,
    singularity_constant,
    singularity_factors,
    singularity_margins,
    singularity_margins_sx,
    wrist_margin,
    wrist_trigger,
)
from kinematics import InvalidInputError
from kinematics.serial import denso_vp6242g, fanuc_m20ia

ROBOTS = [fanuc_m20ia(), denso_vp6242g()]
IDS = [r.name for r in ROBOTS]
FANUC = ROBOTS[0]


def scales(robot):
    p = robot.params
    r3 = math.hypot(p.a[3], p.d[3])
    return np.array([r3, p.a[1] + p.a[2] + r3, math.pi / 2])


def det_J(robot, q):
    return np.linalg.det(robot.jacobian(q))


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_det_J_is_the_product_of_the_three_factors(robot):
    Q = robot.random_q(500, np.random.default_rng(0))
    f = singularity_factors(robot, Q)
    k = singularity_constant(robot)
    np.testing.assert_allclose(np.linalg.det(robot.jacobian(Q)), k * f.elbow * f.shoulder * np.sin(f.wrist),
                               atol=1e-14)
    if robot is FANUC:
        assert k == pytest.approx(-0.79, abs=1e-15)   # -a2 (Table 3-2)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_every_root_of_det_J_along_random_sweeps_is_a_root_of_one_factor(robot):
    rng = np.random.default_rng(1)
    sc = scales(robot)
    n_roots = 0
    for _ in range(12):
        q0, q1 = robot.random_q(2, rng)
        t = np.linspace(0.0, 1.0, 801)
        Q = q0 + t[:, None] * (q1 - q0)

        def detf(s):
            return det_J(robot, q0 + s * (q1 - q0))

        def fac(s):
            f = singularity_factors(robot, q0 + s * (q1 - q0))
            return np.array([f.elbow, f.shoulder, f.wrist])

        d = np.linalg.det(robot.jacobian(Q))
        roots_det = [brentq(detf, t[i], t[i + 1], xtol=1e-15) for i in np.flatnonzero(np.sign(d[:-1]) != np.sign(d[1:]))]
        for s in roots_det:
            assert np.min(np.abs(fac(s)) / sc) <= 1e-6
        F = np.stack([fac(s) for s in t])
        roots_fac = []
        for j in range(3):
            for i in np.flatnonzero(np.sign(F[:-1, j]) != np.sign(F[1:, j])):
                s = brentq(lambda s: fac(s)[j], t[i], t[i + 1], xtol=1e-15)
                roots_fac.append(s)
                assert abs(detf(s)) <= 1e-9
        # one-to-one: no factor vanishes where det J does not, and no det J root without a factor root
        assert len(roots_fac) == len(roots_det)
        np.testing.assert_allclose(np.sort(roots_fac), np.sort(roots_det), atol=1e-8)
        n_roots += len(roots_det)
    assert n_roots > 3  # the sweeps did cross singular sets


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_wrist_factor_is_exactly_zero_at_theta5_zero(robot):
    q = robot.random_q(20, np.random.default_rng(2))
    q[:, 4] = -robot.params.theta_offset[4]
    s = serial_singularity(robot, q)
    assert np.all(s.wrist == 0.0)
    assert np.all(s.det == 0.0)
    assert np.max(np.abs(np.linalg.det(robot.jacobian(q)))) < 1e-15
    assert np.max(s.sigma_min) < 1e-12


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_factors_are_the_geometric_distances(robot):
    Q = robot.random_q(200, np.random.default_rng(3))
    f = singularity_factors(robot, Q)
    F = robot.frames(Q)
    C = F[:, 3, :3, 3]                                    # wrist centre
    o2, o3 = F[:, 1, :3, 3], F[:, 2, :3, 3]               # points on axes 2 and 3
    line = (o3 - o2) / np.linalg.norm(o3 - o2, axis=1, keepdims=True)
    dist_upper_arm = np.linalg.norm(np.cross(C - o2, line), axis=1)
    np.testing.assert_allclose(np.abs(f.elbow), dist_upper_arm, atol=1e-12)
    C0 = (np.linalg.inv(robot.params.T_base_0) @ np.c_[C, np.ones(len(C))].T).T
    np.testing.assert_allclose(np.abs(f.shoulder), np.hypot(C0[:, 0], C0[:, 1]), atol=1e-12)
    # wrist: the angle between the axis-4 and axis-6 lines
    z4, z6 = F[:, 3, :3, 2], F[:, 5, :3, 2]
    ang = np.arccos(np.clip(np.abs(np.sum(z4 * z6, axis=1)), 0, 1))
    np.testing.assert_allclose(np.abs(f.wrist), ang, atol=1e-7)


def test_sigma_min_and_manipulability_of_J():
    Q = FANUC.random_q(50, np.random.default_rng(4))
    s = serial_singularity(FANUC, Q)
    J = FANUC.jacobian(Q)
    np.testing.assert_allclose(s.manipulability, np.sqrt(np.linalg.det(J @ np.swapaxes(J, -1, -2))), rtol=1e-9)
    np.testing.assert_allclose(s.manipulability, np.abs(s.det), rtol=1e-9)
    for j, sm in zip(J, s.sigma_min):
        assert sm == pytest.approx(1.0 / np.linalg.norm(np.linalg.inv(j), 2), rel=1e-9)


def test_thesis_theta3_90_versus_the_exact_elbow_condition():
    p = FANUC.params
    a3, d4 = p.a[3], p.d[3]
    # exact: J2 + J3 = atan2(d4, a3) = 73.33 deg (stretched arm) for any J2
    for J2 in (-40.0, -16.0, 0.0, 30.0):
        J3 = math.degrees(math.atan2(d4, a3)) - J2
        q = FANUC.dh_from_controller(np.radians([10, J2, J3, 5, 40, 0]))
        assert singularity_factors(FANUC, q).elbow == pytest.approx(0.0, abs=1e-15)
        assert abs(det_J(FANUC, q)) < 1e-14
        assert elbow_trigger(FANUC, q, mode="exact").value == pytest.approx(0.0, abs=1e-14)
    # the thesis's J3 = 90 deg is exact only with the upper arm tilted back by atan2(a3, d4) = 16.67 deg
    q = FANUC.dh_from_controller(np.radians([0, -math.degrees(math.atan2(a3, d4)), 90, 0, 40, 0]))
    assert singularity_factors(FANUC, q).elbow == pytest.approx(0.0, abs=1e-15)
    # ... at J2 = 0 it fires 16.67 deg before the stretched arm; the elbow factor there is -a3
    q = FANUC.dh_from_controller(np.radians([0, 0, 90, 0, 40, 0]))
    t_thesis, t_exact = elbow_trigger(FANUC, q), elbow_trigger(FANUC, q, mode="exact")
    assert t_thesis.active and t_thesis.value == pytest.approx(0.0, abs=1e-15)
    assert not t_exact.active and math.degrees(t_exact.value) == pytest.approx(-16.6678, abs=1e-3)
    assert singularity_factors(FANUC, q).elbow == pytest.approx(-a3, abs=1e-15)


def test_thesis_triggers():
    rob = FANUC
    for j5, on in ((3.9, True), (-3.9, True), (4.1, False)):          # Δθ5min = 4.0 deg (§7.3)
        q = rob.dh_from_controller(np.radians([0, 10, 20, 30, j5, 0]))
        t = wrist_trigger(rob, q)
        assert bool(t.active) is on and math.degrees(t.value) == pytest.approx(j5)
    Q = rob.random_q(100, np.random.default_rng(5))
    t = shoulder_trigger(rob, Q, threshold=0.3)
    C = rob.wrist_center(Q)
    np.testing.assert_allclose(t.value, C[:, :2], atol=1e-12)
    assert np.array_equal(t.active, np.all(np.abs(C[:, :2]) <= 0.3, axis=1))
    te = shoulder_trigger(rob, Q, threshold=0.3, mode="exact")
    np.testing.assert_allclose(np.abs(te.value), np.hypot(C[:, 0], C[:, 1]), atol=1e-12)
    # a wrist centre on axis 1 fires both
    rho = singularity_factors(rob, Q).shoulder
    assert np.array_equal(te.active, np.abs(rho) <= 0.3)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_factor_and_margin_gradients_match_central_differences(robot):
    rng = np.random.default_rng(6)
    h = 1e-6
    for q in robot.random_q(10, rng):
        G = factor_gradients(robot, q)
        Gn = np.empty((3, 6))
        for k in range(6):
            qp, qm = q.copy(), q.copy()
            qp[k] += h
            qm[k] -= h
            fp, fm = singularity_factors(robot, qp), singularity_factors(robot, qm)
            Gn[:, k] = (np.array([fp.elbow, fp.shoulder, qp[4]]) - np.array([fm.elbow, fm.shoulder, qm[4]])) / (2 * h)
        np.testing.assert_allclose(G, Gn, atol=1e-8)
        for fn, mn in ((wrist_margin, 0.07), (elbow_margin, 0.05), (shoulder_margin, 0.1)):
            m = fn(robot, q, mn, side=-1.0)
            gn = np.empty(6)
            for k in range(6):
                qp, qm = q.copy(), q.copy()
                qp[k] += h
                qm[k] -= h
                gn[k] = (fn(robot, qp, mn, -1.0).value[0] - fn(robot, qm, mn, -1.0).value[0]) / (2 * h)
            np.testing.assert_allclose(m.gradient[0, :6], gn, atol=1e-8)
            assert np.all(m.gradient[0, 6:] == 0.0)


def test_margins_take_the_current_side_by_default():
    q = FANUC.dh_from_controller(np.radians([0, 10, 20, 0, -30, 0]))   # J5 = -30 deg -> q5 = +30 deg
    assert wrist_margin(FANUC, q, 0.0).value[0] == pytest.approx(math.radians(30))
    assert wrist_margin(FANUC, q, 0.0, side=-1).value[0] == pytest.approx(-math.radians(30))
    m = singularity_margins(FANUC, q)
    assert m.names == ("wrist", "elbow", "shoulder") and np.all(m.value[1:] > -0.1)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_casadi_twins_equal_the_numeric_margins(robot):
    qs = ca.SX.sym("q", 6)
    mins, sides = (0.07, 0.05, 0.1), (1.0, -1.0, 1.0)
    g = singularity_margins_sx(robot, qs, mins, sides)
    f = ca.Function("f", [qs], [g, ca.jacobian(g, qs)])
    for q in robot.random_q(20, np.random.default_rng(7)):
        m = singularity_margins(robot, q, mins, sides)
        v, G = f(q)
        np.testing.assert_allclose(np.array(v).ravel(), m.value, atol=1e-14)
        np.testing.assert_allclose(np.array(G), m.gradient[:, :6], atol=1e-14)


def test_bad_input_is_named():
    with pytest.raises(InvalidInputError, match="mode"):
        elbow_trigger(FANUC, FANUC.home, mode="approx")
    with pytest.raises(InvalidInputError, match="mode"):
        shoulder_trigger(FANUC, FANUC.home, mode="x")
    with pytest.raises(InvalidInputError, match="threshold"):
        wrist_trigger(FANUC, FANUC.home, threshold=-1.0)
    with pytest.raises(InvalidInputError, match="q"):
        serial_singularity(FANUC, np.zeros(5))
    with pytest.raises(InvalidInputError, match="side"):
        wrist_margin(FANUC, FANUC.home, side=0.5)
    with pytest.raises(InvalidInputError, match="side"):
        singularity_margins_sx(FANUC, ca.SX.sym("q", 6), (0.1, 0.1, 0.1), (1.0, None, 1.0))
