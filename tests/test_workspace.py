import math

import numpy as np
import pytest

from constraints.workspace import (
    PolarWorkspace,
    constant_orientation_workspace,
    leg_discriminants,
    radial_boundary,
    reachability_map,
    tool_orientations,
    vertex_space_volume,
    workspace_figure,
)
from kinematics import InvalidInputError, UnreachableError
from kinematics.platform import Rss6Platform
from kinematics.serial import denso_vp6242g, fanuc_m20ia
from kinematics.transforms import matrix_from_euler_zyx

FANUC = fanuc_m20ia()
PLAT = Rss6Platform.thesis()


@pytest.fixture(scope="module")
def ws():
    return constant_orientation_workspace(PLAT, spacing=4e-3)


def distance_range_to_circle(P, A, u, r):
    """Independent geometry: min and max distance from points P (..., 3) to the circle of radius r about A in
    the vertical plane spanned by u and e_z."""
    n = np.cross(u, [0.0, 0.0, 1.0])
    d = P - A
    h = d @ n
    rho = np.linalg.norm(d - h[..., None] * n, axis=-1)
    return np.hypot(rho - r, h), np.hypot(rho + r, h)


# ---------------------------------------------------------------------------------------------- serial
def test_polar_coordinates_round_trip_eq_4_10():
    w = PolarWorkspace.from_robot(FANUC)
    rng = np.random.default_rng(0)
    pol = np.c_[rng.uniform(0.1, 1.8, 100), rng.uniform(-1.5, 1.5, 100), rng.uniform(-3.1, 3.1, 100)]
    np.testing.assert_allclose(w.polar(w.cartesian(pol)), pol, atol=1e-12)
    # Eq. 4-10 by hand for one point
    R, th, al = 1.2, 0.3, -0.7
    np.testing.assert_allclose(w.cartesian([R, th, al]) - w.centre,
                               [R * math.cos(th) * math.cos(al), R * math.cos(th) * math.sin(al), R * math.sin(th)])


@pytest.mark.parametrize("robot", [FANUC, denso_vp6242g()], ids=["fanuc", "denso"])
def test_polar_workspace_radius_is_the_exact_reach_of_the_wrist_centre(robot):
    w = PolarWorkspace.from_robot(robot)
    p = robot.params
    # stretched arm pointing horizontally outwards: elbow factor 0, wrist centre level with axis 2
    q = robot.home.copy()
    q[2] = -math.atan2(-math.sin(p.alpha[3]) * p.d[3], p.a[3]) - p.theta_offset[2]
    from scipy.optimize import brentq

    def height(t2):
        qq = q.copy()
        qq[1] = t2
        return robot.wrist_center(qq)[2] - w.centre[2]

    ts = np.linspace(-np.pi, np.pi, 721)
    hs = [height(t) for t in ts]
    best = 0.0
    for i in range(720):
        if hs[i] * hs[i + 1] < 0:
            qq = q.copy()
            qq[1] = brentq(height, ts[i], ts[i + 1], xtol=1e-14)
            best = max(best, w.polar(robot.wrist_center(qq))[0])
    assert best == pytest.approx(w.radius[1], abs=1e-12)
    C = robot.wrist_center(robot.random_q(5000, np.random.default_rng(1)))
    assert np.all(w.polar(C)[:, 0] <= w.radius[1] + 1e-12)
    assert np.all(w.contains(C)) and np.all(w.margins(C)[:, 1] >= 0)
    assert not np.any(w.contains(w.cartesian([[w.radius[1] * 1.01, 0.0, 0.0]])))


def test_reachability_map_agrees_with_the_ik_and_its_limit_handling():
    rng = np.random.default_rng(2)
    pts = rng.uniform([-1.9, -1.9, -1.0], [1.9, 1.9, 2.3], (60, 3))
    O = tool_orientations(6)
    m = reachability_map(FANUC, pts, O)
    assert m.reachable.shape == (60, 6) and 0 < m.fraction.mean() < 1
    for i, p in enumerate(pts):
        for k, R in enumerate(O):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, p
            try:
                FANUC.ik(T)
                ok = True
            except UnreachableError:
                ok = False
            assert ok == m.reachable[i, k], (i, k)
    # beyond the wrist centre's reach plus the flange offset nothing is reachable
    w = PolarWorkspace.from_robot(FANUC)
    far = w.cartesian(np.c_[np.full(20, w.radius[1] + FANUC.params.d[5] + 0.01), rng.uniform(-1, 1, 20),
                            rng.uniform(-3, 3, 20)])
    assert not reachability_map(FANUC, far).reachable.any()
    # a joint margin can only shrink the map
    assert np.all(reachability_map(FANUC, pts, O, margin=0.2).reachable <= m.reachable)


def test_tool_orientations_are_rotations_spread_over_the_cap():
    O = tool_orientations(50, max_tilt=math.radians(60))
    np.testing.assert_allclose(O @ np.swapaxes(O, -1, -2), np.broadcast_to(np.eye(3), O.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(O), 1.0, atol=1e-12)
    tilt = np.degrees(np.arccos(-O[:, 2, 2]))
    assert tilt.max() <= 60.0 + 1e-9 and tilt.min() < 10.0


# ---------------------------------------------------------------------------------------------- platform
def test_vertex_space_volume_is_pappus_2_pi2_r_L2():
    P = PLAT.params
    c0 = P.A[0] - P.T[0]                                    # top origin with T_1 at the crank centre
    ext = P.L[0] + P.r[0] + 0.01
    full = np.c_[c0 - ext, c0 + ext]
    one = constant_orientation_workspace(PLAT, spacing=3e-3, legs=[0], bounds=full, refine=0)
    v = vertex_space_volume(PLAT, 0)
    assert v == pytest.approx(2 * math.pi**2 * P.r[0] * P.L[0] ** 2)
    assert one.volume == pytest.approx(v, rel=5e-3)
    # the default bounds keep the half above the base plane (the vertex space is symmetric about it)
    half = constant_orientation_workspace(PLAT, spacing=3e-3, legs=[0], refine=0)
    assert half.volume == pytest.approx(v / 2, rel=5e-3) and len(half.boundary) == 0


def test_workspace_membership_equals_independent_circle_geometry(ws):
    G = np.stack(np.meshgrid(*ws.axes, indexing="ij"), axis=-1)
    P = PLAT.params
    R = matrix_from_euler_zyx(*ws.orientation)
    inside = np.ones(G.shape[:-1], bool)
    for i in range(6):
        dmin, dmax = distance_range_to_circle(G + R @ P.T[i], P.A[i], P.crank_dir[i], P.r[i])
        inside &= (dmin <= P.L[i]) & (P.L[i] <= dmax)
    assert np.array_equal(inside, ws.inside) and ws.inside.sum() > 1000
    # inside points are poses the IK closes, and FK gives them back
    idx = np.argwhere(ws.inside)[:: max(1, ws.inside.sum() // 15)]
    for i, j, k in idx:
        pose = np.r_[ws.axes[0][i], ws.axes[1][j], ws.axes[2][k], ws.orientation]
        theta = PLAT.ik(pose)
        np.testing.assert_allclose(PLAT.fk(theta, guess=pose), pose, atol=1e-9)


def test_workspace_volume_converges_and_the_boundary_is_on_the_surface(ws):
    fine = constant_orientation_workspace(PLAT, spacing=3e-3, refine=0)
    assert fine.volume == pytest.approx(ws.volume, rel=0.02)
    R = matrix_from_euler_zyx(*ws.orientation)
    D = leg_discriminants(PLAT, ws.boundary, R).min(axis=-1)
    assert np.max(np.abs(D)) < 1e-10 and len(ws.boundary) > 500
    rb = radial_boundary(PLAT, ws, n_polar=12, n_azimuth=24)
    assert rb.star_shaped
    d_in = leg_discriminants(PLAT, rb.centre + 0.99 * (rb.points - rb.centre), R).min(axis=-1)
    d_out = leg_discriminants(PLAT, rb.centre + 1.01 * (rb.points - rb.centre), R).min(axis=-1)
    assert np.all(d_in > 0) and np.all(d_out < 0)


def test_actuator_box_workspace_is_a_subset_with_cranks_in_range(ws):
    box = constant_orientation_workspace(PLAT, spacing=4e-3, actuator_box=True, refine=0)
    assert np.all(box.inside <= ws.inside) and 0 < box.volume < ws.volume
    G = np.stack(np.meshgrid(*box.axes, indexing="ij"), axis=-1)[box.inside]
    th = PLAT.ik(np.c_[G, np.zeros((len(G), 3))])
    assert np.all(np.abs(th) <= PLAT.params.theta_limit)
    assert box.inside[tuple(np.argmin(np.abs(a - h)) for a, h in zip(box.axes, PLAT.home_pose[:3]))]


def test_workspace_figure_is_written(ws, tmp_path):
    out = workspace_figure(ws, tmp_path / "sub" / "ws.png", platform=PLAT)
    assert out.exists() and out.stat().st_size > 20_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_input_is_named():
    with pytest.raises(InvalidInputError, match="legs"):
        constant_orientation_workspace(PLAT, legs=[6])
    with pytest.raises(InvalidInputError, match="spacing"):
        constant_orientation_workspace(PLAT, spacing=0.0)
    with pytest.raises(InvalidInputError, match="bounds"):
        constant_orientation_workspace(PLAT, bounds=np.zeros((3, 2)))
    with pytest.raises(InvalidInputError, match="orientation"):
        constant_orientation_workspace(PLAT, orientation=(0.0, 0.0))
    with pytest.raises(InvalidInputError, match="margin"):
        reachability_map(FANUC, np.zeros((1, 3)), margin=-1.0)
    with pytest.raises(InvalidInputError, match="points"):
        reachability_map(FANUC, np.zeros((4, 2)))
    with pytest.raises(InvalidInputError, match="tool_orientations"):
        tool_orientations(0)
