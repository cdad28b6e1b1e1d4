import numpy as np
import pytest

from kinematics.errors import InvalidInputError
from kinematics.transforms import (
    T_from_pose, check_transform, euler_zyx_from_matrix, euler_zyx_rate_matrix, interpolate_T, inv_T,
    make_T, matrix_from_euler_zyx, pose_error, pose_from_T, rot_x, rot_y, rot_z, skew, so3_exp, so3_log,
)

rng = np.random.default_rng(0)


def random_T(n):
    w = rng.normal(size=(n, 3))
    return make_T(so3_exp(w), rng.normal(size=(n, 3)))


def test_euler_zyx_is_eq_5_3_and_round_trips():
    e = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], size=(500, 3))
    R = matrix_from_euler_zyx(*e.T)
    np.testing.assert_allclose(R[7], rot_z(e[7, 0]) @ rot_y(e[7, 1]) @ rot_x(e[7, 2]), atol=1e-15)
    np.testing.assert_allclose(euler_zyx_from_matrix(R), e, atol=1e-12)


def test_elementary_rotations_are_right_handed():
    np.testing.assert_allclose(rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-15)


def test_pose_vector_round_trip_and_inverse():
    T = random_T(200)
    np.testing.assert_allclose(T_from_pose(pose_from_T(T)), T, atol=1e-12)
    np.testing.assert_allclose(T @ inv_T(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)


def test_so3_exp_log_round_trip_including_near_pi():
    w = rng.normal(size=(2000, 3))
    n = w / np.linalg.norm(w, axis=1, keepdims=True)
    ang = np.concatenate([rng.uniform(0, np.pi - 1e-3, 1000), np.pi - rng.uniform(0, 1e-6, 1000)])
    w = n * ang[:, None]
    np.testing.assert_allclose(so3_log(so3_exp(w)), w, atol=1e-9)
    # exp against the matrix exponential of the skew matrix (independent oracle)
    from scipy.linalg import expm
    np.testing.assert_allclose(so3_exp(w[3]), expm(skew(w[3])), atol=1e-12)


def test_pose_error_is_first_order_twist():
    T = random_T(1)[0]
    xi = 1e-6 * rng.normal(size=6)
    T2 = make_T(so3_exp(xi[3:]) @ T[:3, :3], T[:3, 3] + xi[:3])
    np.testing.assert_allclose(pose_error(T, T2), xi, atol=1e-15)
    assert np.allclose(pose_error(T, T), 0.0)


def test_euler_rate_matrix_against_finite_differences():
    pose = np.r_[0, 0, 0, rng.uniform(-1, 1, 3)]
    rates = rng.normal(size=3)
    h = 1e-6
    Rp = T_from_pose(pose + h * np.r_[0, 0, 0, rates])[:3, :3]
    Rm = T_from_pose(pose - h * np.r_[0, 0, 0, rates])[:3, :3]
    W = (Rp - Rm) / (2 * h) @ T_from_pose(pose)[:3, :3].T
    omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(euler_zyx_rate_matrix(pose) @ rates, omega, atol=1e-8)


def test_interpolate_endpoints():
    T0, T1 = random_T(2)
    np.testing.assert_allclose(interpolate_T(T0, T1, 0.0), T0, atol=1e-12)
    np.testing.assert_allclose(interpolate_T(T0, T1, 1.0), T1, atol=1e-12)


@pytest.mark.parametrize("bad, msg", [
    (np.eye(3), "expected shape"),
    (np.full((4, 4), np.nan), "non-finite"),
    (np.diag([1.0, 2.0, 1.0, 1.0]), "not orthonormal"),
    (np.diag([1.0, 1.0, -1.0, 1.0]), "det"),
    (np.vstack([np.eye(4)[:3], [1, 0, 0, 1]]), "last row"),
])
def test_check_transform_names_the_problem(bad, msg):
    with pytest.raises(InvalidInputError, match=msg):
        check_transform(bad, "T_test")


def test_check_transform_names_batch_index():
    T = np.broadcast_to(np.eye(4), (3, 4, 4)).copy()
    T[2, 0, 0] = 3.0
    with pytest.raises(InvalidInputError, match=r"index \(2,\)"):
        check_transform(T, "T_batch")


def test_scalar_rodrigues_equals_the_batched_one():
    from kinematics.transforms import so3_exp_one
    w = np.vstack([rng.normal(size=(200, 3)), np.zeros((1, 3)), np.full((1, 3), 1e-9), [[np.pi, 0, 0]]])
    out = np.empty((3, 3))
    for v in w:
        np.testing.assert_allclose(so3_exp_one(*v), so3_exp(v), atol=1e-14)
        assert so3_exp_one(*v, out=out) is out
