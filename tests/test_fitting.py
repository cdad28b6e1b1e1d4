"""Circle, sphere and plane fits; the frame definitions of §5.3."""

from __future__ import annotations

import numpy as np
import pytest

from kinematics.errors import InvalidInputError
from kinematics.fitting import (
    define_base_frame,
    define_platform_frame,
    define_roller_frame,
    fit_circle,
    fit_plane,
    fit_sphere,
    frame_from_axes,
    point_plane_distance,
    project_onto_plane,
)
from kinematics.platform import hexagon_from_sides
from kinematics.transforms import T_from_pose, inv_T

C = np.array([0.12, -0.2, 0.03])
N = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
E1 = np.cross(N, [1.0, 0, 0]) / np.linalg.norm(np.cross(N, [1.0, 0, 0]))
E2 = np.cross(N, E1)
T_SB = T_from_pose([0.4, -1.1, 0.8, 0.7, 0.3, -0.5])


def _arc(th, r=0.038455):
    return C + r * (np.cos(th)[:, None] * E1 + np.sin(th)[:, None] * E2)


def _cap(n, rng, R=6.35e-3, c=C):
    d = rng.standard_normal((n, 3))
    d[:, 2] = np.abs(d[:, 2]) + 0.3
    return c + R * d / np.linalg.norm(d, axis=1, keepdims=True)


def _apply(T, p):
    return p @ T[:3, :3].T + T[:3, 3]


def test_noiseless_fits_are_exact():
    rng = np.random.default_rng(0)
    for pts in (_arc(np.linspace(-0.9, 0.9, 7)), _arc(np.array([-0.5, 0.1, 0.9]))):
        c = fit_circle(pts)
        assert np.linalg.norm(c.centre - C) <= 1e-9 and abs(c.radius - 0.038455) <= 1e-9
        assert abs(abs(c.normal @ N) - 1) < 1e-12
    s = fit_sphere(_cap(5, rng))
    assert np.linalg.norm(s.centre - C) <= 1e-9 and abs(s.radius - 6.35e-3) <= 1e-9
    p = fit_plane(C + rng.uniform(-0.1, 0.1, (6, 1)) * E1 + rng.uniform(-0.1, 0.1, (6, 1)) * E2, up=N)
    assert np.linalg.norm(p.normal - N) < 1e-12 and p.rms < 1e-12


def test_circle_normal_follows_point_order():
    th = np.linspace(-0.9, 0.9, 7)
    assert fit_circle(_arc(th)).normal @ N > 0.999
    assert fit_circle(_arc(th[::-1])).normal @ N < -0.999


@pytest.mark.parametrize("fit", ["circle", "sphere", "plane"])
def test_fits_degrade_smoothly_with_noise(fit):
    """The centre (normal) error grows in proportion to the noise: no jumps, no bias at small noise."""
    errs = []
    for s in (1e-6, 1e-5, 1e-4):
        rng = np.random.default_rng(11)
        e = []
        for _ in range(60):
            if fit == "circle":
                pts = _arc(np.linspace(-0.9, 0.9, 7))
                e.append(np.linalg.norm(fit_circle(pts + s * rng.standard_normal(pts.shape)).centre - C))
            elif fit == "sphere":
                pts = _cap(8, rng)
                e.append(np.linalg.norm(fit_sphere(pts + s * rng.standard_normal(pts.shape)).centre - C))
            else:
                pts = C + rng.uniform(-0.15, 0.15, (8, 1)) * E1 + rng.uniform(-0.15, 0.15, (8, 1)) * E2
                e.append(
                    np.linalg.norm(np.cross(fit_plane(pts + s * rng.standard_normal(pts.shape)).normal, N))
                )
        errs.append(np.sqrt(np.mean(np.square(e))))
    r1, r2 = errs[1] / errs[0], errs[2] / errs[1]
    assert 7 < r1 < 13 and 7 < r2 < 13


def test_plane_helpers():
    p = fit_plane(np.array([[0, 0, 1.0], [1, 0, 1], [0, 1, 1], [1, 1, 1]]), up=[0, 0, -1])
    assert np.allclose(p.normal, [0, 0, -1])
    assert point_plane_distance([0.3, 0.2, 3.0], p) == pytest.approx(-2.0)
    assert np.allclose(project_onto_plane([[0.3, 0.2, 3.0]], p), [[0.3, 0.2, 1.0]])


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: fit_circle(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])), "collinear"),
        (lambda: fit_circle(np.zeros((2, 3))), "at least 3"),
        (lambda: fit_sphere(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0], [2, 1, 0]])), "coplanar"),
        (lambda: fit_plane(np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2.0]])), "collinear"),
        (
            lambda: fit_sphere(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan]])),
            r"non-finite .*\(3, 2\)",
        ),
        (lambda: frame_from_axes([0, 0, 0], [0, 0, 2], [0, 0, 1]), "parallel"),
    ],
)
def test_bad_fit_input(call, match):
    with pytest.raises(InvalidInputError, match=match):
        call()


# ---------------------------------------------------------------------------------------------- frames

# A base laid out as the thesis numbers it: x towards the midpoint of A2A3 (long side b), origin the centre.
A_BASE = hexagon_from_sides(0.208886, 0.279226, np.radians([-120.0 + 60, 60.0, 180.0]))
_mid = 0.5 * (A_BASE[1] + A_BASE[2])
A_BASE = A_BASE @ np.array(T_from_pose([0, 0, 0, -np.arctan2(_mid[1], _mid[0]), 0, 0])[:3, :3]).T


def test_base_frame_layout_fixture():
    m = 0.5 * (A_BASE[1] + A_BASE[2])
    assert abs(m[1]) < 1e-12 and m[0] > 0
    assert np.linalg.norm(A_BASE[1] - A_BASE[2]) == pytest.approx(0.279226)


@pytest.mark.parametrize("labels", [(1, 2, 3, 4, 5, 6), (2, 3, 4, 5)])
def test_define_base_frame_recovers_the_frame(labels):
    rng = np.random.default_rng(2)
    idx = [i - 1 for i in labels]
    A_prime = A_BASE[idx] + [0.0, 0.0, 0.045]  # revolute centres above the plate
    plate = np.c_[rng.uniform(-0.3, 0.3, (6, 2)), np.zeros(6)]
    fd = define_base_frame(_apply(T_SB, A_prime), labels, _apply(T_SB, plate), up=T_SB[:3, 2])
    assert np.abs(fd.T - T_SB).max() < 1e-9
    assert np.allclose(fd.projected, A_BASE[idx], atol=1e-9) and fd.circle_rms < 1e-9
    assert np.allclose(fd.points[:, 2], 0.045, atol=1e-9)


def test_define_platform_frame_recovers_the_frame():
    rng = np.random.default_rng(3)
    T_st = T_SB @ T_from_pose([0.01, -0.02, 0.13, 0.05, -0.03, 0.2])
    top = A_BASE * 0.9 + [0, 0, -0.012]  # sphere centres under the top surface
    surf = np.c_[rng.uniform(-0.25, 0.25, (5, 2)), np.zeros(5)]
    fd = define_platform_frame(_apply(T_st, top), range(1, 7), _apply(T_st, surf), base_point=T_SB[:3, 3])
    assert np.abs(fd.T - T_st).max() < 1e-9
    # the base point decides the sign of z: from below, z points up
    flipped = define_platform_frame(
        _apply(T_st, top),
        range(1, 7),
        _apply(T_st, surf),
        base_point=_apply(T_st, np.array([[0, 0, 1.0]]))[0],
    )
    assert flipped.T[:3, 2] @ T_st[:3, 2] < -0.999


def test_define_roller_frame():
    rng = np.random.default_rng(4)
    T_s_roller = T_SB @ T_from_pose([0.5, 0.2, 0.3, 1.0, 0.2, -0.1])
    flange = np.c_[rng.uniform(-0.05, 0.05, (5, 2)), np.full(5, -0.2)]  # flange plane z = -0.2
    face_a = (
        np.c_[rng.uniform(-0.1, 0.1, 5), np.zeros(5), rng.uniform(0, 0.1, 5)]
        @ T_from_pose([0, 0, 0, 0, 0, 0.6])[:3, :3].T
    )  # both contain the x axis
    face_b = (
        np.c_[rng.uniform(-0.1, 0.1, 5), np.zeros(5), rng.uniform(0, 0.1, 5)]
        @ T_from_pose([0, 0, 0, 0, 0, -0.7])[:3, :3].T
    )
    T = define_roller_frame(
        T_s_roller[:3, 3],
        _apply(T_s_roller, flange),
        _apply(T_s_roller, face_a),
        _apply(T_s_roller, face_b),
        z_hint=T_s_roller[:3, 2],
        x_hint=T_s_roller[:3, 0],
    )
    assert np.abs(T - T_s_roller).max() < 1e-9
    assert np.abs(inv_T(T) @ T_s_roller - np.eye(4)).max() < 1e-9


def test_frame_definition_bad_input():
    plate = np.c_[np.random.default_rng(0).uniform(-0.3, 0.3, (6, 2)), np.zeros(6)]
    with pytest.raises(InvalidInputError, match="joint 2 is needed"):
        define_base_frame(A_BASE[2:], (3, 4, 5, 6), plate, up=[0, 0, 1])
    with pytest.raises(InvalidInputError, match="duplicated joint numbers"):
        define_base_frame(A_BASE[:4], (2, 3, 3, 4), plate, up=[0, 0, 1])
    with pytest.raises(InvalidInputError, match="4 labels for 6"):
        define_base_frame(A_BASE, (1, 2, 3, 4), plate, up=[0, 0, 1])
    face = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    with pytest.raises(InvalidInputError, match="parallel"):
        define_roller_frame([0, 0, 0], face, face, face + [0, 0, 1], z_hint=[0, 0, 1])
