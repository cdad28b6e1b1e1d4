import casadi as ca
import numpy as np
import pytest

from constraints.limits import JointLimits, crank_angles_and_gradient
from kinematics import InvalidInputError, UnreachableError
from kinematics.cell import Cell

CELL = Cell.default()
LIM = JointLimits.from_cell(CELL)


def random_x(rng, cell=CELL, q_margin=0.1, pose_scale=0.5):
    q = cell.robot.random_q(1, rng, margin=q_margin)[0]
    while True:  # a platform pose inside the actuator box
        pose = cell.pose_home + rng.uniform(-1, 1, 6) * pose_scale * np.r_[0.02, 0.02, 0.02, 0.08, 0.08, 0.08]
        det = cell.platform.ik_detail(pose)
        if det.reachable.all() and cell.platform.in_actuator_range(det.theta):
            return np.r_[q, pose, rng.uniform(-np.pi, np.pi)]


def central_diff(f, x, h=1e-6):
    f0 = np.asarray(f(x))
    G = np.empty(f0.shape + x.shape)
    for k in range(len(x)):
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        G[..., k] = (np.asarray(f(xp)) - np.asarray(f(xm))) / (2 * h)
    return G


def test_serial_box_is_table_4_1_in_the_controller_convention():
    # Table 4-1 (deg, controller convention): at the controller zero, each margin is the distance to the limit
    m = LIM.serial_margins(CELL.robot.home)
    lo = np.array([-170, -100, -60, -200, -120, -270.0])
    hi = np.array([170, 125, 250, 200, 120, 270.0])
    np.testing.assert_allclose(np.degrees(m.value[0::2]), -lo, atol=1e-12)
    np.testing.assert_allclose(np.degrees(m.value[1::2]), hi, atol=1e-12)
    # the thesis's J5 trigger: 0.2 deg before the limit (J5 at 119.8 deg, §7.3)
    q = CELL.robot.dh_from_controller(np.radians([0, 0, 0, 0, 119.8, 0]))
    assert np.degrees(LIM.serial_margins(q).select(["J5_upper"]).value[0]) == pytest.approx(0.2, abs=1e-9)


def test_serial_margins_agree_with_within_limits():
    rng = np.random.default_rng(0)
    J = rng.uniform(np.radians(-300), np.radians(300), size=(300, 6))
    Q = CELL.robot.dh_from_controller(J)
    for q in Q:
        inside = bool(CELL.robot.within_limits(q, 0.05))
        assert (LIM.serial_margins(q).value.min() >= 0.05) == inside


def test_position_margin_gradients_match_central_differences():
    rng = np.random.default_rng(1)
    for _ in range(10):
        x = random_x(rng)
        m = LIM.position_margins(x)
        G = central_diff(lambda y: LIM.position_margins(y).value, x)
        np.testing.assert_allclose(m.gradient, G, atol=1e-7)
        assert m.names == LIM.position_names and m.gradient.shape == (24, 13)


def test_crank_angles_equal_the_platform_ik_and_its_jacobian():
    rng = np.random.default_rng(2)
    for _ in range(20):
        pose = random_x(rng)[6:12]
        th, G, D = crank_angles_and_gradient(CELL.platform, pose)
        np.testing.assert_allclose(th, CELL.platform.ik(pose), atol=1e-13)
        np.testing.assert_allclose(G, CELL.platform.theta_jacobian(pose), atol=1e-10)
        np.testing.assert_allclose(D, CELL.platform.ik_detail(pose).discriminant, atol=1e-15)
        m = LIM.crank_margins(pose)
        np.testing.assert_allclose(m.value[0::2], th + 0.9948, atol=1e-15)   # thesis §4.3.1 range
        np.testing.assert_allclose(m.value[1::2], 0.9948 - th, atol=1e-15)


def test_position_values_of_many_configurations_equal_the_single_ones():
    rng = np.random.default_rng(3)
    X = np.array([random_x(rng) for _ in range(7)])
    lim = JointLimits.from_cell(CELL, spindle_position=(-1.0, 2.0))
    V = lim.position_values(X)
    for x, v in zip(X, V):
        np.testing.assert_allclose(v, lim.position_margins(x).value, atol=1e-14)
    assert V.shape == (7, 26) and lim.position_names[-2:] == ("spindle_lower", "spindle_upper")
    np.testing.assert_allclose(V[:, -2:], np.c_[X[:, 12] + 1.0, 2.0 - X[:, 12]])


def test_spindle_is_unbounded_by_default():
    assert LIM.spindle_margins(123.0).size == 0
    assert not LIM.has_spindle_position and len(LIM.position_names) == 24


def test_velocity_margins_use_the_true_crank_rates():
    rng = np.random.default_rng(4)
    for _ in range(5):
        x = random_x(rng)
        xdot = rng.normal(size=13) * np.r_[np.full(6, 0.5), np.full(3, 0.01), np.full(3, 0.05), 1.0]
        m = LIM.velocity_margins(x, xdot)
        h = 1e-6
        th_dot = (CELL.platform.ik(x[6:12] + h * xdot[6:12]) - CELL.platform.ik(x[6:12] - h * xdot[6:12])) / (2 * h)
        vc = CELL.platform.params.velocity
        np.testing.assert_allclose(m.select([f"crankv{i}_upper" for i in range(1, 7)]).value, vc - th_dot, atol=1e-7)
        Jd = CELL.robot.controller_from_dh(xdot[:6]) - CELL.robot.controller_from_dh(np.zeros(6))
        np.testing.assert_allclose(m.value[1:12:2], CELL.robot.limits.velocity - Jd, atol=1e-12)
        np.testing.assert_allclose(m.value[24:], [xdot[12] + CELL.spindle.velocity, CELL.spindle.velocity - xdot[12]])
        # the margins are affine in the rates: the gradient is exact
        G = central_diff(lambda v: LIM.velocity_margins(x, v).value, xdot)
        np.testing.assert_allclose(m.gradient, G, atol=1e-7)


def test_crank_acceleration_includes_the_velocity_product_term():
    rng = np.random.default_rng(5)
    x = random_x(rng)
    pd, pdd = rng.normal(size=6) * 0.02, rng.normal(size=6) * 0.05
    xdot, xddot = np.r_[np.zeros(6), pd, 0.0], np.r_[np.zeros(6), pdd, 0.0]
    h = 1e-3

    def theta(t):
        return CELL.platform.ik(x[6:12] + pd * t + 0.5 * pdd * t * t)

    th_dd = (theta(h) - 2 * theta(0.0) + theta(-h)) / h**2
    m = LIM.acceleration_margins(x, xddot, xdot)
    ac = CELL.platform.params.acceleration
    np.testing.assert_allclose(m.select([f"cranka{i}_upper" for i in range(1, 7)]).value, ac - th_dd, atol=1e-5)
    # without the rates only the linear term G pose_ddot is kept
    m0 = LIM.acceleration_margins(x, xddot)
    G = CELL.platform.theta_jacobian(x[6:12])
    np.testing.assert_allclose(m0.value[13:24:2], ac - G @ pdd, atol=1e-12)


@pytest.mark.parametrize("cell", [CELL, Cell.denso_bowl()], ids=["fanuc", "denso"])
def test_casadi_twins_equal_the_numeric_margins_and_gradients(cell):
    lim = JointLimits.from_cell(cell, spindle_position=(-3.0, 3.0))
    xs = ca.SX.sym("x", 13)
    g = lim.position_margins_sx(xs)
    f = ca.Function("f", [xs], [g, ca.jacobian(g, xs)])
    rng = np.random.default_rng(6)
    for _ in range(10):
        x = random_x(rng, cell)
        m = lim.position_margins(x)
        v, G = f(x)
        np.testing.assert_allclose(np.array(v).ravel(), m.value, atol=1e-12)
        np.testing.assert_allclose(np.array(G), m.gradient, atol=1e-10)


def test_bad_input_is_named():
    with pytest.raises(InvalidInputError, match="q"):
        LIM.serial_margins(np.zeros(5))
    with pytest.raises(InvalidInputError, match="x"):
        LIM.position_margins(np.r_[np.zeros(12), np.nan])
    with pytest.raises(InvalidInputError, match="13"):
        LIM.position_margins(np.zeros(12))
    with pytest.raises(InvalidInputError, match="xdot"):
        LIM.velocity_margins(np.r_[CELL.robot.home, CELL.pose_home, 0.0], np.zeros(3))
    with pytest.raises(InvalidInputError, match="spindle_position"):
        JointLimits.from_cell(CELL, spindle_position=(1.0, -1.0))
    far = CELL.pose_home + np.r_[0, 0, 0.3, 0, 0, 0]
    with pytest.raises(UnreachableError) as err:
        LIM.crank_margins(far)
    assert err.value.legs
