import math

import casadi as ca
import numpy as np
import pytest
import trimesh
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from constraints.collision import CollisionBody, CollisionModel, surface_samples
from kinematics import InvalidInputError
from kinematics.cell import Cell
from kinematics.transforms import T_from_pose, make_T, so3_exp

CELL = Cell.default()
X0 = np.r_[CELL.robot.home, CELL.pose_home, 0.0]


def fib(n):
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (1 + math.sqrt(5)) * i
    s = np.sqrt(1 - z * z)
    return np.c_[s * np.cos(phi), s * np.sin(phi), z]


def dense(body, T, h=1e-3):
    """Independent dense surface samples (world frame) of a test body."""
    if body.shape in ("box", "capsule", "cylinder"):
        P = surface_samples(body.shape, body.dims, h)
    else:
        hull = trimesh.convex.convex_hull(body.samples)
        P = np.vstack([hull.vertices, trimesh.sample.sample_surface_even(hull, int(hull.area / h**2), seed=0)[0]])
    return P @ T[:3, :3].T + T[:3, 3]


def brute_convex(PA, PB):
    """Signed distance of two convex sets from point samples: max over directions of the support gap."""
    def gap(n):
        n = n / np.linalg.norm(n)
        return (PB @ n).min() - (PA @ n).max()

    D = fib(1200)
    g = np.array([gap(n) for n in D])
    best = D[np.argmax(g)]
    res = minimize(lambda v: -gap(v), best, method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-8})
    s = max(-res.fun, g.max())
    if s > 0:   # separated: the nearest sample pair is an independent estimate too
        s2 = cKDTree(PB).query(PA)[0].min()
        assert abs(s2 - s) < 1e-3
    return s


def model_of(a, b):
    return CollisionModel(CELL, [a, b], [(a.name, b.name)])


def test_convex_signed_distances_match_dense_sampling():
    rng = np.random.default_rng(0)
    shapes = [
        lambda n, T: CollisionBody.box(n, "world", (0.08, 0.05, 0.03), T),
        lambda n, T: CollisionBody.capsule(n, "world", 0.02, 0.06, T),
        lambda n, T: CollisionBody.cylinder(n, "world", 0.025, 0.05, T),
        lambda n, T: CollisionBody.convex(n, "world", rng.normal(size=(12, 3)) * 0.03, T),
    ]
    signs = []
    for ia, ib in [(0, 1), (0, 2), (3, 1), (2, 3)]:
        for sep in (0.015, 0.003, -0.01):
            Ta = make_T(so3_exp(rng.normal(size=3)), np.zeros(3))
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            Tb = make_T(so3_exp(rng.normal(size=3)), 0.06 * u)
            A, B = shapes[ia]("a", Ta), shapes[ib]("b", Tb)
            m = model_of(A, B)
            d0 = m.pair_distance(X0, 0, gradient=False).distance
            Tb[:3, 3] += (sep - d0) * u * 0.9                         # move towards the target separation
            A, B = shapes[ia]("a", Ta), shapes[ib]("b", Tb)
            r = model_of(A, B).pair_distance(X0, 0, gradient=False)
            ref = brute_convex(dense(A, Ta, 1.5e-3), dense(B, Tb, 1.5e-3))
            assert r.distance == pytest.approx(ref, abs=1e-3), (ia, ib, sep)
            assert np.sign(r.distance) == np.sign(ref)
            assert r.distance == pytest.approx(r.normal @ (r.point_b - r.point_a), abs=1e-9)
            signs.append(np.sign(ref))
    assert min(signs) < 0 < max(signs)


def icosphere(r=0.1, sub=3):
    return trimesh.creation.icosphere(subdivisions=sub, radius=r)


def brute_mesh(mesh, PB):
    """Signed distance mesh -> convex samples: nearest sample distance when outside, else minus the depth of
    the deepest sample (dense mesh samples, trimesh's inside test)."""
    PM = np.vstack([mesh.vertices, trimesh.sample.sample_surface_even(mesh, 80_000, seed=0)[0]])
    dist = cKDTree(PM).query(PB)[0]
    inside = mesh.contains(PB)
    return -dist[inside].max() if inside.any() else dist.min()


@pytest.mark.parametrize("gap", [0.03, 0.004, -0.006, -0.02])
def test_mesh_box_signed_distance_matches_dense_sampling(gap):
    mesh = icosphere()
    rng = np.random.default_rng(1)
    R = so3_exp(rng.normal(size=3))
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    size = np.array([0.05, 0.04, 0.03])
    # place the box along u, then slide it to the wanted gap (found with the model itself, then checked)
    M = CollisionBody.mesh("m", "world", mesh.vertices, mesh.faces)
    for _ in range(3):
        Tb = make_T(R, (0.1 + 0.04 + (gap if _ else 0.0)) * u)
        B = CollisionBody.box("b", "world", size, Tb, sample_spacing=2e-3)
        d = model_of(B, M).pair_distance(X0, 0, gradient=False).distance
        if abs(d - gap) < 2e-3:
            break
    Tb = make_T(R, Tb[:3, 3] + (gap - d) * u)
    B = CollisionBody.box("b", "world", size, Tb, sample_spacing=2e-3)
    r = model_of(B, M).pair_distance(X0, 0, gradient=False)
    ref = brute_mesh(mesh, dense(B, Tb, 1.5e-3))
    assert r.distance == pytest.approx(ref, abs=1e-3) and np.sign(r.distance) == np.sign(ref)
    assert r.distance == pytest.approx(r.normal @ (r.point_b - r.point_a), abs=1e-9)


def test_a_body_entirely_inside_the_mesh_is_negative():
    # coal reports the positive distance to the surface here; the model reports the penetration depth
    mesh = icosphere(0.1)
    B = CollisionBody.box("b", "world", (0.02, 0.02, 0.02), T_from_pose([0.03, 0, 0, 0, 0, 0]), sample_spacing=5e-3)
    M = CollisionBody.mesh("m", "world", mesh.vertices, mesh.faces)
    r = model_of(M, B).pair_distance(X0, 0, gradient=False)
    ref = brute_mesh(mesh, dense(B, B.T_frame_body, 1.5e-3))
    assert r.distance < 0 and r.distance == pytest.approx(ref, abs=1e-3)
    # the same pair in the other order: the same signed distance, the normal reversed
    r2 = model_of(B, M).pair_distance(X0, 0, gradient=False)
    assert r2.distance == pytest.approx(r.distance) and np.allclose(r2.normal, -r.normal)


def cylinder_mandrel(r=0.12, L=0.5, nt=96, nz=20):
    m = trimesh.creation.cylinder(radius=r, height=L, sections=nt)
    m.apply_translation([0, 0, L / 2 + 0.005])
    return m


@pytest.fixture(scope="module")
def default_model():
    return CollisionModel.default(CELL, mandrel=cylinder_mandrel())


def random_clear_x(model, rng):
    while True:
        x = np.r_[CELL.robot.random_q(1, rng, margin=0.3)[0],
                  CELL.pose_home + rng.uniform(-1, 1, 6) * np.r_[0.005, 0.005, 0.005, 0.02, 0.02, 0.02],
                  rng.uniform(-3, 3)]
        c = model.distances(x, gradient=False)
        if c.distance.min() > 0.01:
            return x


def test_distance_gradients_match_central_differences(default_model):
    m = default_model
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(4):
        x = random_clear_x(m, rng)
        c = m.distances(x)
        G = np.empty_like(c.gradient)
        for k in range(13):
            xp, xm = x.copy(), x.copy()
            xp[k] += h
            xm[k] -= h
            G[:, k] = (m.distances(xp, False).distance - m.distances(xm, False).distance) / (2 * h)
        np.testing.assert_allclose(c.gradient, G, atol=1e-4)   # GJK on curved shapes: ~1e-5
        # the gradient is the normal times the relative witness velocity: nothing moves the world
        assert np.all(np.isfinite(c.gradient))


def test_roller_contact_pose_keeps_the_head_clear(default_model):
    # the roller pressing on the cylinder, normal to it: the head's front face is 30 mm behind the contact
    T_mr = make_T(np.column_stack([[0, 0, 1.0], [0, -1.0, 0], [1.0, 0, 0]]), [-0.12, 0.0, 0.25])
    q = CELL.robot.ik(CELL.flange_target(T_mr, CELL.pose_home, 0.0))
    x = np.r_[q, CELL.pose_home, 0.0]
    r = default_model.pair_distance(x, ("head", "mandrel"))
    assert r.distance == pytest.approx(0.03, abs=1e-6)


def test_plan_check_and_clearance_margins(default_model):
    m = default_model
    rng = np.random.default_rng(3)
    X = np.array([random_clear_x(m, rng) for _ in range(3)])
    rep = m.check(X, minimum=0.05)
    assert rep.distance.shape == (3, len(m.pairs))
    for x, row in zip(X, rep.distance):
        np.testing.assert_allclose(row, m.distances(x, False).distance)
    np.testing.assert_allclose(rep.min_distance, rep.distance.min(axis=1))
    assert np.array_equal(rep.colliding, rep.min_distance < 0.05)
    mg = m.clearance_margins(X[0], minimum=0.02)
    np.testing.assert_allclose(mg.value, rep.distance[0] - 0.02)
    assert mg.names[0] == f"clearance_{m.pairs[0][0]}_{m.pairs[0][1]}"
    # a colliding waypoint is found: drive the head into the mandrel
    T_mr = make_T(np.column_stack([[0, 0, 1.0], [0, -1.0, 0], [1.0, 0, 0]]), [-0.05, 0.0, 0.25])
    q = CELL.robot.ik(CELL.flange_target(T_mr, CELL.pose_home, 0.0))
    rep2 = m.check(np.vstack([X, np.r_[q, CELL.pose_home, 0.0]]))
    assert rep2.first_collision == 3 and rep2.min_distance[3] < 0


def test_casadi_clearance_function_equals_the_numeric_margins(default_model):
    m = default_model
    f = m.clearance_function(minimum=0.02)
    xs = ca.MX.sym("x", 13)
    J = ca.Function("J", [xs], [ca.jacobian(f(xs), xs)])
    x = random_clear_x(m, np.random.default_rng(4))
    mg = m.clearance_margins(x, 0.02)
    np.testing.assert_allclose(np.array(f(x)).ravel(), mg.value, atol=1e-12)
    np.testing.assert_allclose(np.array(J(x)), mg.gradient, atol=1e-12)


def test_configuration_errors_are_named():
    a = CollisionBody.box("a", "world", (0.1, 0.1, 0.1))
    mesh = icosphere()
    m1 = CollisionBody.mesh("m1", "world", mesh.vertices, mesh.faces)
    m2 = CollisionBody.mesh("m2", "world", mesh.vertices, mesh.faces)
    with pytest.raises(InvalidInputError, match="unknown body 'b'"):
        CollisionModel(CELL, [a], [("a", "b")])
    with pytest.raises(InvalidInputError, match="mesh-mesh"):
        CollisionModel(CELL, [m1, m2], [("m1", "m2")])
    with pytest.raises(InvalidInputError, match="frame"):
        CollisionBody.box("c", "elbow", (0.1, 0.1, 0.1))
    with pytest.raises(InvalidInputError, match="size"):
        CollisionBody.box("c", "world", (0.1, -0.1, 0.1))
    with pytest.raises(InvalidInputError, match="x"):
        CollisionModel(CELL, [a, m1], [("a", "m1")]).distances(np.zeros(12))
    with pytest.raises(InvalidInputError, match="faces"):
        CollisionBody.mesh("m", "world", mesh.vertices, np.array([[0, 1, 10**6]]))
    pairs = CollisionModel.default(CELL, pairs=[("head", "top")]).pairs
    assert pairs == (("head", "top"),)
