import math

import numpy as np
import pytest

from constraints.process import (
    ALIGNMENT_NAMES,
    ProcessLimits,
    alignment_margins,
    alignment_values,
    geodesic_curvature,
    layup_speed_margins,
    roller_alignment,
    steering_margins,
    steering_radius_for_tow,
)
from kinematics import InvalidInputError
from kinematics.cell import Cell
from kinematics.transforms import make_T, matrix_from_euler_zyx, so3_exp

CELL = Cell.default()


def random_x(rng):
    q = CELL.robot.random_q(1, rng, margin=0.2)[0]
    pose = CELL.pose_home + rng.uniform(-1, 1, 6) * np.r_[0.005, 0.005, 0.005, 0.02, 0.02, 0.02]
    return np.r_[q, pose, rng.uniform(-3, 3)]


def test_alignment_angles_of_constructed_rotations():
    rng = np.random.default_rng(0)
    for _ in range(50):
        Tc = make_T(so3_exp(rng.normal(size=3)), rng.normal(size=3))
        a, b, g = rng.uniform(-0.3, 0.3, 3)
        Tr = Tc @ make_T(matrix_from_euler_zyx(a, b, g), rng.normal(size=3) * 0.01)
        al = roller_alignment(Tr, Tc)
        np.testing.assert_allclose([al.axis, al.lead, al.tilt], [a, b, g], atol=1e-12)
        # the normal error is the angle between the pressing axes
        assert al.normal == pytest.approx(math.acos(np.clip(Tr[:3, 2] @ Tc[:3, 2], -1, 1)), abs=1e-7)
    # lead leans the pressing axis forward (towards the tangent x), tilt sideways
    Tr = make_T(matrix_from_euler_zyx(0.0, 0.1, 0.0))
    assert Tr[0, 2] > 0 and roller_alignment(Tr, np.eye(4)).normal == pytest.approx(0.1)


def test_alignment_margins_and_their_gradient():
    lim = ProcessLimits(normal_tolerance=math.radians(3), axis_tolerance=math.radians(2),
                        lead_range=(-0.05, 0.1), tilt_range=(-0.08, 0.02))
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(8):
        x = random_x(rng)
        Tr = CELL.roller_in_mandrel(x[:6], x[6:12], x[12])
        Tc = Tr @ make_T(so3_exp(rng.normal(size=3) * 0.03))         # a course frame near the roller
        m = alignment_margins(CELL, x, Tc, lim)
        assert m.names == ALIGNMENT_NAMES
        al = roller_alignment(Tr, Tc)
        np.testing.assert_allclose(m.value, [lim.normal_tolerance - al.normal, al.axis + lim.axis_tolerance,
                                             lim.axis_tolerance - al.axis, al.lead + 0.05, 0.1 - al.lead,
                                             al.tilt + 0.08, 0.02 - al.tilt], atol=1e-14)
        G = np.empty((7, 13))
        for k in range(13):
            xp, xm = x.copy(), x.copy()
            xp[k] += h
            xm[k] -= h
            vp = alignment_values(CELL.roller_in_mandrel(xp[:6], xp[6:12], xp[12]), Tc, lim)
            vm = alignment_values(CELL.roller_in_mandrel(xm[:6], xm[6:12], xm[12]), Tc, lim)
            G[:, k] = (vp - vm) / (2 * h)
        np.testing.assert_allclose(m.gradient, G, atol=1e-7)


def test_thesis_steering_radius_and_its_tow_width_scaling():
    lim = ProcessLimits()
    assert lim.min_steering_radius == pytest.approx(0.635)            # 3.175 mm tows (thesis §6.4.1 B)
    assert steering_radius_for_tow(6.35e-3) == pytest.approx(1.27)
    assert ProcessLimits(tow_width=6.35e-3).min_steering_radius == pytest.approx(1.27)
    assert ProcessLimits(min_steering_radius=0.4).max_geodesic_curvature == pytest.approx(2.5)
    # planar arcs of radius 0.5 m and 0.8 m: the first is too tight for 3.175 mm tows
    for R, ok in ((0.5, False), (0.8, True)):
        t = np.linspace(0, 1.0, 200)
        P = np.c_[R * np.cos(t), R * np.sin(t), np.zeros_like(t)]
        k = geodesic_curvature(P, np.tile([0.0, 0.0, 1.0], (200, 1)))
        np.testing.assert_allclose(k, 1.0 / R, rtol=1e-4)
        assert np.all((steering_margins(k, lim) > 0) == ok)


def test_geodesic_curvature_of_analytic_surface_curves():
    t = np.linspace(0.0, 4 * np.pi, 2000)
    # a helix is a geodesic of its cylinder (radius 0.2 m, outward normal)
    P = np.c_[0.2 * np.cos(t), 0.2 * np.sin(t), 0.05 * t]
    n = np.c_[np.cos(t), np.sin(t), np.zeros_like(t)]
    assert np.max(np.abs(geodesic_curvature(P, n))) < 1e-4
    # a circle of latitude at polar angle th on a sphere of radius rho: |κ_g| = cot(th) / rho
    rho, th = 0.3, 0.9
    u = np.linspace(0, 2 * np.pi, 2000)
    P = rho * np.c_[np.sin(th) * np.cos(u), np.sin(th) * np.sin(u), np.full_like(u, np.cos(th))]
    k = geodesic_curvature(P, P / rho)
    np.testing.assert_allclose(np.abs(k), 1 / (rho * math.tan(th)), rtol=1e-4)
    # a great circle is a geodesic
    P = rho * np.c_[np.cos(u), np.zeros_like(u), np.sin(u)]
    assert np.max(np.abs(geodesic_curvature(P, P / rho))) < 1e-6


def test_layup_speed_is_the_roller_speed_along_the_course():
    rng = np.random.default_rng(2)
    lim = ProcessLimits(speed_range=(0.01, 0.1))
    for _ in range(5):
        x = random_x(rng)
        xdot = rng.normal(size=13) * 0.05
        Tc = CELL.roller_in_mandrel(x[:6], x[6:12], x[12]) @ make_T(so3_exp(rng.normal(size=3) * 0.1))
        m = layup_speed_margins(CELL, x, xdot, Tc, lim)
        h = 1e-6
        ys = [x + s * h * xdot for s in (1, -1)]
        p = [CELL.roller_in_mandrel(y[:6], y[6:12], y[12])[:3, 3] for y in ys]
        v = Tc[:3, 0] @ (p[0] - p[1]) / (2 * h)
        np.testing.assert_allclose(m.value, [v - 0.01, 0.1 - v], atol=1e-8)
        np.testing.assert_allclose(m.gradient[0] @ xdot, v, atol=1e-8)


def test_bad_input_is_named():
    with pytest.raises(InvalidInputError, match="lead_range"):
        ProcessLimits(lead_range=(0.1, -0.1))
    with pytest.raises(InvalidInputError, match="normal_tolerance"):
        ProcessLimits(normal_tolerance=0.0)
    with pytest.raises(InvalidInputError, match="tow_width"):
        ProcessLimits(tow_width=-1.0)
    with pytest.raises(InvalidInputError, match="T_mandrel_course"):
        roller_alignment(np.eye(4), np.zeros((4, 4)))
    with pytest.raises(InvalidInputError, match="x"):
        alignment_margins(CELL, np.zeros(6), np.eye(4))
    with pytest.raises(InvalidInputError, match="T_mandrel_course"):
        alignment_margins(CELL, np.r_[CELL.robot.home, CELL.pose_home, 0.0], np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(InvalidInputError, match="points"):
        geodesic_curvature(np.zeros((3, 3)), np.zeros((3, 3)))
