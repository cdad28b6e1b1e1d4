"""Mandrels: closest points, normals, curvatures, regions, domain, sampling, meshes, specs.

Oracles: implicit equations of the analytic surfaces, the closest-point property (query - foot is
along the normal and no mesh vertex is closer), finite differences of the normal field (shape
operator), analytic principal curvatures, trimesh's own closest point, round trips.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from planner.errors import MandrelError, MeshError
from planner.mandrels import (
    Bowl,
    Cone,
    Cylinder,
    MeshMandrel,
    Plane,
    Sphere,
    Torus,
    YShape,
    mandrel_from_dict,
)

RNG = np.random.default_rng(7)

PARAMETRIC = [
    Cylinder(0.05, 0.3),
    Cone(0.05, 0.1, 0.3),
    Cone(0.08, 0.0, 0.2),
    Sphere(0.05),
    Torus(0.1, 0.03),
    Bowl(0.062, 0.03, None, 0.008),
    Bowl(0.08, 0.02, 0.05, 0.0),
    Plane(0.3, 0.2),
]
YS = YShape()


def _near_surface(m, n=200, noise=3e-3):
    s = m.sample(n, seed=3)
    return s.points + RNG.normal(size=s.points.shape) * noise


@pytest.mark.parametrize("m", PARAMETRIC + [YS], ids=lambda m: repr(m)[:40])
def test_projection_is_a_closest_point(m):
    q = _near_surface(m)
    sp = m.project(q)
    # idempotent, on the surface
    sp2 = m.project(sp.points)
    assert np.allclose(sp2.points, sp.points, atol=1e-12)
    assert np.max(np.abs(sp2.distance)) < 1e-12
    # unit normals, query - foot along the normal with the signed distance (interior points)
    assert np.allclose(np.linalg.norm(sp.normals, axis=1), 1.0)
    inner = m.margin(sp.points) > 5e-3
    if isinstance(m, Bowl) and m.fillet == 0:  # a crease: feet on the crease edge are not along n
        inner &= np.hypot(np.hypot(sp.points[:, 0], sp.points[:, 1]) - m.radius, sp.points[:, 2]) > 1e-6
    v = q - sp.points
    assert np.allclose(v[inner], (sp.distance[:, None] * sp.normals)[inner], atol=1e-9)
    # no vertex of a fine mesh of the surface is closer than the foot
    mesh = m.to_mesh(0.003)
    from scipy.spatial import cKDTree

    dmin, _ = cKDTree(mesh.vertices).query(q[inner])
    assert np.all(np.abs(sp.distance[inner]) <= dmin + 1e-12)


def test_analytic_surface_equations():
    pts = _near_surface(Cylinder(0.05, 0.3))
    f = Cylinder(0.05, 0.3).project(pts).points
    assert np.allclose(np.hypot(f[:, 0], f[:, 1]), 0.05, atol=1e-15)
    s = Sphere(0.05)
    f = s.project(_near_surface(s)).points
    assert np.allclose(np.linalg.norm(f - s.centre, axis=1), 0.05, atol=1e-15)
    c = Cone(0.05, 0.1, 0.3)
    f = c.project(_near_surface(c)).points
    inner = (f[:, 2] > 1e-9) & (f[:, 2] < 0.3 - 1e-9)
    assert np.allclose(np.hypot(f[inner, 0], f[inner, 1]), 0.05 + 0.05 * f[inner, 2] / 0.3, atol=1e-15)
    t = Torus(0.1, 0.03)
    f = t.project(_near_surface(t)).points
    assert np.allclose((np.hypot(f[:, 0], f[:, 1]) - 0.1) ** 2 + (f[:, 2] - 0.03) ** 2, 0.03**2, atol=1e-15)


def _fd_shape(m, p, t, eps=1e-6):
    a = m.normal(p + eps * t)
    b = m.normal(p - eps * t)
    return (a - b) / (2 * eps)


@pytest.mark.parametrize("m", PARAMETRIC + [YS], ids=lambda m: repr(m)[:40])
def test_curvature_matches_finite_differences_of_the_normal(m):
    s = m.sample(60, seed=11)
    p = s.points
    pc = m.curvature(p)
    assert np.all(pc.k1 >= pc.k2 - 1e-12)
    assert np.allclose(np.einsum("ij,ij->i", pc.d1, pc.d2), 0, atol=1e-9)
    assert np.allclose(np.einsum("ij,ij->i", pc.d1, s.normals), 0, atol=1e-9)
    S = pc.shape_operator()
    for d in (pc.d1, pc.d2, (pc.d1 + pc.d2) / math.sqrt(2)):
        fd = _fd_shape(m, p, d)
        # skip samples within eps of a curvature jump (bowl fillet ends)
        ok = np.abs(np.linalg.norm(fd, axis=1) - np.linalg.norm(np.einsum("nij,nj->ni", S, d), axis=1)) < 1.0
        assert ok.mean() > 0.9
        assert np.allclose(fd[ok], np.einsum("nij,nj->ni", S, d)[ok], atol=2e-4 * max(1.0, np.abs(pc.k1).max()))
    # normal_curvature = Euler's formula
    t = (pc.d1 + 2 * pc.d2) / math.sqrt(5)
    _, kn = m.normal_curvature(p, t)
    assert np.allclose(kn, pc.k1 * 0.2 + pc.k2 * 0.8, atol=1e-9)


def test_analytic_principal_curvatures():
    c = Cylinder(0.05, 0.3).curvature([0.05, 0, 0.1])
    assert (c.k1[0], c.k2[0]) == pytest.approx((20.0, 0.0), abs=1e-12)
    s = Sphere(0.04).curvature([0, 0.04, 0.04])
    assert (s.k1[0], s.k2[0]) == pytest.approx((25.0, 25.0), abs=1e-9)
    t = Torus(0.1, 0.03)
    out = t.curvature([0.13, 0, 0.03])
    assert (out.k1[0], out.k2[0]) == pytest.approx((1 / 0.03, 1 / 0.13), rel=1e-12)
    inn = t.curvature([0.07, 0, 0.03])
    assert (inn.k1[0], inn.k2[0]) == pytest.approx((1 / 0.03, -1 / 0.07), rel=1e-12)
    co = Cone(0.05, 0.1, 0.3)
    phi = co.half_angle
    k = co.curvature([0.075, 0, 0.15])
    assert (k.k1[0], k.k2[0]) == pytest.approx((math.cos(phi) / 0.075, 0.0), abs=1e-12)
    b = Bowl(0.06, 0.03, None, 0.01)
    assert b.curvature([0, 0, 0.06]).k1[0] == pytest.approx(1 / 0.06)
    assert b.region([[0, 0, 0.07]])[0] == "shell" and b.region([[0.085, 0, 0.001]])[0] == "rim"
    kf = b.curvature(b.project([[0.06 + 0.01 - 0.01 * math.sqrt(0.5), 0.0, 0.01 - 0.01 * math.sqrt(0.5)]]).points)
    assert kf.k2[0] == pytest.approx(-1 / 0.01, rel=1e-9)  # concave fillet meridian


def test_margin_and_domain():
    c = Cylinder(0.05, 0.3)
    m = c.margin([[0.05, 0, 0.1], [0.05, 0, -0.01], [0.05, 0, 0.31]])
    assert m == pytest.approx([0.1, -0.01, -0.01])
    assert np.all(np.isinf(Sphere(0.05).margin([[0, 0, 0.0]])))
    assert np.all(np.isinf(Torus(0.1, 0.03).margin([[0.13, 0, 0.03]])))
    b = Bowl(0.062, 0.03)
    assert b.margin([[0.092, 0, 0]])[0] == pytest.approx(0.0, abs=1e-12)
    assert b.margin([[0.1, 0, 0]])[0] < 0
    pl = Plane(0.3, 0.2)
    assert pl.margin([[0.15, 0, 0], [0, 0.11, 0]]) == pytest.approx([0.0, -0.01])
    assert c.on_surface([[0.05, 0, 0.1], [0.06, 0, 0.1]]).tolist() == [True, False]


@pytest.mark.parametrize("m", PARAMETRIC + [YS], ids=lambda m: repr(m)[:40])
def test_scalar_kernel_equals_vectorised(m):
    q = _near_surface(m, 50)
    sp = m.project(q)
    k = m.kernel()
    t = RNG.normal(size=q.shape)
    _, kn = m.normal_curvature(sp.points, t)
    for i in range(len(q)):
        r = k.project(*q[i])
        assert np.allclose(r[:3], sp.points[i], atol=1e-12) and np.allclose(r[3:], sp.normals[i], atol=1e-10)
        assert k.margin(*q[i]) == pytest.approx(float(m.margin(q[i:i + 1])[0]), abs=1e-12)
        assert k.project_kn(*sp.points[i], *t[i])[6] == pytest.approx(float(kn[i]), abs=1e-4 * (1 + abs(kn[i])))


@pytest.mark.parametrize("m", PARAMETRIC + [YS], ids=lambda m: repr(m)[:40])
def test_mesh_export_is_oriented_and_on_the_surface(m):
    mesh = m.to_mesh(0.006)
    assert mesh.is_winding_consistent
    assert np.max(np.abs(m.project(mesh.vertices).distance)) < 1e-12
    fn = mesh.face_normals
    assert np.min(np.einsum("ij,ij->i", fn, m.normal(mesh.triangles_center))) > 0.95
    fr = mesh.metadata["face_regions"]
    assert len(fr) == len(mesh.faces) and set(fr) <= set(m.regions)


def test_sampling_is_area_uniform():
    b = Bowl(0.06, 0.03, None, 0.0)  # hemisphere + flat annulus, no fillet
    s = b.sample(20000, seed=1)
    assert np.max(b.distance(s.points)) < 1e-12
    shell, rim = 2 * math.pi * 0.06**2, math.pi * (0.09**2 - 0.06**2)
    frac = np.mean(s.regions == "shell")
    assert frac == pytest.approx(shell / (shell + rim), abs=0.015)


def test_yshape_geometry():
    y = YS
    assert y.regions == ("A", "B", "C", "junction")
    mesh = y.to_mesh(0.005)
    assert mesh.euler_number == -1  # a sphere with three holes (pair of pants)
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    assert set(counts.tolist()) == {1, 2}
    # pure branches are exact cylinders of radius r about their axes
    for b in "ABC":
        i = y.branch_index(b)
        p = np.array([y.branch_point(b, t, ph) for t in np.linspace(y.junction_length[i] + 1e-3, y.lengths[i], 7)
                      for ph in np.linspace(0, 6, 7)])
        assert np.max(np.abs(y.project(p).distance)) < 1e-14
        assert set(y.region(p)) == {b}
        k = y.curvature(p)
        assert np.allclose(k.k1, 1 / y.radius, atol=1e-9) and np.allclose(k.k2, 0, atol=1e-9)
    # mirror symmetry x -> -x (B <-> C)
    q = _near_surface(y, 40)
    qm = q * [-1, 1, 1]
    assert np.allclose(y.project(qm).points, y.project(q).points * [-1, 1, 1], atol=1e-12)
    # the whole part fits a 0.5 m box, starts at z = 0
    lo, hi = mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-12) and np.all(hi - lo < 0.5)
    with pytest.raises(MandrelError, match="branch"):
        y.axis("D")
    with pytest.raises(MandrelError, match="length_b"):
        YShape(length_b=0.05)


def test_route_reference_is_branch_axis_on_pure_branches():
    y = YS
    ref = y.route_reference("A", "B")
    pa = y.branch_point("A", 0.2, 1.0)
    pb = y.branch_point("B", 0.2, 1.0)
    assert np.allclose(ref(pa[None])[0], -y.axis("A"))
    assert np.allclose(ref(pb[None])[0], y.axis("B"))
    assert np.allclose(ref.at(*pa), -y.axis("A")) and np.allclose(ref.at(*pb), y.axis("B"))
    with pytest.raises(MandrelError):
        y.route_reference("A", "A")


def test_spec_round_trip_and_errors():
    for m in PARAMETRIC + [YS]:
        d = m.to_dict()
        m2 = mandrel_from_dict(d)
        assert type(m2) is type(m) and m2.to_dict() == d
        assert m2.dimensions() == {k: v for k, v in d.items() if k != "kind"}
    with pytest.raises(MandrelError, match="valid kinds"):
        mandrel_from_dict({"kind": "banana"})
    with pytest.raises(MandrelError, match="radius"):
        Cylinder(-0.01, 0.3)
    with pytest.raises(MandrelError, match="length"):
        Cylinder(0.05, float("nan"))
    with pytest.raises(MandrelError, match="minor_radius"):
        Torus(0.05, 0.06)
    with pytest.raises(MandrelError, match="depth"):
        Bowl(0.05, 0.02, depth=0.08)
    with pytest.raises(MandrelError, match="points"):
        Cylinder(0.05, 0.3).project([[1.0, 2.0]])


# ---- meshes -------------------------------------------------------------------------------------
def test_mesh_from_file_formats_and_curvature(tmp_path):
    ico = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    for ext in ("stl", "obj", "ply"):
        path = tmp_path / f"ball.{ext}"
        ico.export(path)
        m = MeshMandrel.from_file(path)
        assert len(m.F) == len(ico.faces)
        pc = m.curvature(ico.vertices[::7] * 1.01)
        assert np.median(pc.k1) == pytest.approx(20.0, rel=0.02)
        assert np.median(pc.k2) == pytest.approx(20.0, rel=0.02)
    mm = MeshMandrel.from_file(tmp_path / "ball.stl", scale=2.0)
    assert mm.mesh.bounds[1][0] == pytest.approx(0.1, rel=1e-6)
    cyl = MeshMandrel.from_mandrel(Cylinder(0.05, 0.3), 0.003)
    pc = cyl.curvature(Cylinder(0.05, 0.3).sample(300, seed=2).points)
    assert np.median(pc.k1) == pytest.approx(20.0, rel=0.01) and abs(np.median(pc.k2)) < 0.2
    assert set(cyl.regions) == {"surface"}


def test_mesh_projection_against_trimesh_and_kernel():
    c = Cylinder(0.05, 0.3)
    m = MeshMandrel.from_mandrel(c, 0.004)
    q = c.sample(300, seed=5).points + RNG.normal(size=(300, 3)) * 0.002
    sp = m.project(q)
    _, d_tm, _ = trimesh.proximity.closest_point(m.mesh, q)
    assert np.all(np.abs(sp.distance) <= d_tm + 1e-12)  # at least as close as trimesh finds
    k = m.kernel()
    for i in range(0, 300, 10):
        r = k.project(*q[i])
        assert np.linalg.norm(np.array(r[:3]) - q[i]) <= abs(sp.distance[i]) + 1e-9
    assert m.margin([[0.05, 0, 0.1]])[0] == pytest.approx(0.1, abs=1e-9)
    assert m.margin([[0.05, 0, 0.305]])[0] < 0
    assert k.margin(0.05, 0.0, 0.1) > 0 and k.margin(0.05, 0.0, 0.305) < 0


def test_bad_meshes(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        MeshMandrel.from_file(tmp_path / "nope.stl")
    bad = tmp_path / "garbage.stl"
    bad.write_bytes(b"\x00\x01 this is not a mesh at all" * 3)
    with pytest.raises(MeshError, match="garbage.stl"):
        MeshMandrel.from_file(bad)
    # three triangles on one edge: non-manifold
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.0]])
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(MeshError, match="non-manifold"):
        MeshMandrel(trimesh.Trimesh(V, F, process=False))
    # inconsistent winding
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])
    with pytest.raises(MeshError, match="winding"):
        MeshMandrel(trimesh.Trimesh(V, np.array([[0, 1, 2], [1, 2, 3]]), process=False))
    with pytest.raises(MeshError, match="trimesh"):
        MeshMandrel("not a mesh")  # type: ignore[arg-type]
