"""Pose from targets (thesis §5.2) and the photogrammetry sensor model."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinematics.errors import InvalidInputError
from kinematics.tracking import (
    DEFAULT_NOISE_STD,
    PhotogrammetrySensor,
    TrackingWarning,
    default_targets,
    pose_covariance_from_targets,
    pose_from_targets,
    predicted_position_rms,
)
from kinematics.transforms import T_from_pose, pose_error

T0 = T_from_pose([0.12, -0.3, 0.9, 2.5, -0.4, 1.1])


def _measure(b, T, noise=0.0, rng=None):
    p = b @ T[:3, :3].T + T[:3, 3]
    if noise:
        p = p + noise * rng.standard_normal(p.shape)
    return p


@pytest.mark.parametrize("n", [3, 4, 6, 8])
def test_noiseless_round_trip(n):
    b = default_targets(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrackingWarning)
        fit = pose_from_targets(b, _measure(b, T0))
    assert np.abs(fit.T - T0).max() < 1e-12
    assert fit.rms < 1e-12 and fit.n_used == n and fit.inliers.all()


def test_coplanar_targets_are_unique():
    b = default_targets(5, height=0.0)
    fit = pose_from_targets(b, _measure(b, T0))
    assert fit.unique and np.abs(fit.T - T0).max() < 1e-12


def test_matches_scipy_align_vectors():
    rng = np.random.default_rng(1)
    b = default_targets(7)
    p = _measure(b, T0, 1e-4, rng)
    fit = pose_from_targets(b, p)
    # independent oracle: scipy's Kabsch on the centred sets gives the same rotation
    R, _ = Rotation.align_vectors(p - p.mean(0), b - b.mean(0))
    assert np.abs(R.as_matrix() - fit.T[:3, :3]).max() < 1e-10
    assert np.allclose(fit.T[:3, 3], p.mean(0) - fit.T[:3, :3] @ b.mean(0), atol=1e-12)


@pytest.mark.parametrize("n", [4, 6, 8])
def test_error_matches_prediction(n):
    """Monte Carlo pose error under 0.085 mm volumetric noise is within 2x (here 15 %) of the prediction."""
    rng = np.random.default_rng(n)
    b = default_targets(n, radius=0.18)
    C = pose_covariance_from_targets(b, T0, DEFAULT_NOISE_STD)
    e = np.array(
        [pose_error(T0, pose_from_targets(b, _measure(b, T0, DEFAULT_NOISE_STD, rng)).T) for _ in range(600)]
    )
    pos = math.sqrt(np.mean(np.sum(e[:, :3] ** 2, 1)))
    rot = math.sqrt(np.mean(np.sum(e[:, 3:] ** 2, 1)))
    assert 0.85 < pos / math.sqrt(np.trace(C[:3, :3])) < 1.15
    assert 0.85 < rot / math.sqrt(np.trace(C[3:, 3:])) < 1.15
    # the body-frame helper agrees with the covariance in the sensor frame (isotropic noise)
    assert predicted_position_rms(b, DEFAULT_NOISE_STD) == pytest.approx(
        math.sqrt(np.trace(C[:3, :3])), rel=1e-9
    )


def test_more_targets_predict_smaller_error():
    errs = [predicted_position_rms(default_targets(n), DEFAULT_NOISE_STD) for n in (4, 6, 8)]
    assert errs[0] > errs[1] > errs[2]


def test_outlier_rejection():
    rng = np.random.default_rng(3)
    b = default_targets(8)
    p = _measure(b, T0, 2e-5, rng)
    p[5] += [2e-3, -1e-3, 0.5e-3]
    bad = pose_from_targets(b, p)
    good = pose_from_targets(b, p, outlier_threshold=2e-4)
    assert not good.inliers[5] and good.inliers.sum() == 7
    assert good.residuals[5] > 2e-3
    assert np.linalg.norm(pose_error(T0, good.T)[:3]) < 0.05e-3 < np.linalg.norm(pose_error(T0, bad.T)[:3])


def test_weights_downweight_a_target():
    rng = np.random.default_rng(4)
    b = default_targets(6)
    p = _measure(b, T0, 1e-4, rng)
    w = np.ones(6)
    w[2] = 1e-12
    fw = pose_from_targets(b, p, weights=w)
    keep = np.arange(6) != 2
    fk = pose_from_targets(b[keep], p[keep])
    assert np.abs(fw.T - fk.T).max() < 1e-9


def test_three_targets_warn():
    b = default_targets(3)
    with pytest.warns(TrackingWarning, match="only 3 targets"):
        fit = pose_from_targets(b, _measure(b, T0))
    assert not fit.unique and fit.warnings


def test_near_collinear_warns():
    b = np.array([[0.0, 0, 0], [0.1, 0.001, 0], [0.2, 0, 0.001], [0.3, 0.001, 0.001]])
    with pytest.warns(TrackingWarning, match="collinear"):
        fit = pose_from_targets(b, _measure(b, T0))
    assert not fit.unique


@pytest.mark.parametrize(
    "b, match",
    [
        (np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]], "at least 3"),
        (np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]), "targets 1 and 2 coincide"),
        (np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]]), "collinear"),
        (
            np.array([[0.0, 0, 0], [0.1, np.nan, 0], [0.2, 0.1, 0], [0.3, 0, 0.1]]),
            r"p_body: non-finite .* \(1, 1\)",
        ),
    ],
)
def test_bad_targets(b, match):
    with pytest.raises(InvalidInputError, match=match):
        pose_from_targets(b, np.nan_to_num(b) + 0.01)


def test_bad_measurements_and_options():
    b = default_targets(5)
    p = _measure(b, T0)
    with pytest.raises(InvalidInputError, match="p_meas: expected shape"):
        pose_from_targets(b, p[:4])
    q = p.copy()
    q[3, 2] = np.inf
    with pytest.raises(InvalidInputError, match="p_meas: non-finite"):
        pose_from_targets(b, q)
    with pytest.raises(InvalidInputError, match="weights"):
        pose_from_targets(b, p, weights=[1, 1, -1, 1, 1])
    with pytest.raises(InvalidInputError, match="outlier_threshold"):
        pose_from_targets(b, p, outlier_threshold=0.0)


# ---------------------------------------------------------------------------------------------- sensor


def test_sensor_rate_latency_and_stamps():
    s = PhotogrammetrySensor(seed=0, latency_frames=1)
    got = []
    for k in range(250):  # 2 s at 8 ms
        t = k * 0.008
        m = s.measure(t, T0)
        if m is not None:
            got.append((t, m))
    assert s.frames in (58, 59)
    assert len(got) == s.frames - 1  # the last frame is still in flight
    for t, m in got:
        assert 0.5 * s.period <= t - m.stamp <= s.period + 0.008 + 1e-12
        assert m.n_visible == 8


def test_sensor_zero_latency_delivers_at_capture():
    s = PhotogrammetrySensor(seed=0, latency_frames=0)
    m = s.measure(0.0, T0)
    assert m is not None and m.stamp == 0.0
    assert s.measure(0.01, T0) is None  # between frames


def test_sensor_noise_is_consistent_with_its_covariance():
    s = PhotogrammetrySensor(seed=2, latency_frames=0)
    d2 = []
    for k in range(400):
        m = s.capture(k / 29.0, T0)
        e = pose_error(T0, m.T)
        d2.append(e @ np.linalg.solve(m.cov, e))
    assert 5.0 < np.mean(d2) < 7.0  # chi^2 with 6 dof


def test_sensor_dropouts_visibility_blackouts():
    s = PhotogrammetrySensor(seed=1, dropout_prob=1.0)
    assert all(s.measure(k * 0.008, T0) is None for k in range(100))
    s = PhotogrammetrySensor(seed=1, target_visibility=0.6, min_targets=5, latency_frames=0)
    ms = [s.capture(0.0, T0) for _ in range(300)]
    seen = [m.n_visible for m in ms if m is not None]
    assert min(seen) >= 5 and sum(m is None for m in ms) > 10
    s = PhotogrammetrySensor(seed=1, blackouts=((0.5, 1.0),), latency_frames=0)
    stamps = [m.stamp for k in range(200) if (m := s.measure(k * 0.008, T0)) is not None]
    assert not any(0.5 <= t < 1.0 for t in stamps) and any(t >= 1.0 for t in stamps)


def test_sensor_outliers_are_rejected():
    s = PhotogrammetrySensor(seed=5, outlier_prob=0.1, outlier_size=3e-3, latency_frames=0)
    errs = [np.linalg.norm(pose_error(T0, s.capture(0.0, T0).T)[:3]) for _ in range(200)]
    assert max(errs) < 0.2e-3


def test_sensor_is_reproducible():
    a = PhotogrammetrySensor(seed=7, dropout_prob=0.3)
    b = PhotogrammetrySensor(seed=7, dropout_prob=0.3)
    for k in range(60):
        ma, mb = a.measure(k * 0.008, T0), b.measure(k * 0.008, T0)
        assert (ma is None) == (mb is None)
        if ma is not None:
            assert np.array_equal(ma.T, mb.T)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"noise_std": -1.0}, "noise_std"),
        ({"latency_frames": 1.5}, "latency"),
        ({"dropout_prob": 1.5}, "dropout_prob"),
        ({"min_targets": 9}, "min_targets"),
        ({"blackouts": ((1.0, 0.5),)}, r"blackouts\[0\]"),
        ({"targets_body": np.zeros((4, 3))}, "coincide"),
    ],
)
def test_sensor_bad_parameters(kw, match):
    with pytest.raises(InvalidInputError, match=match):
        PhotogrammetrySensor(**kw)


def test_sensor_bad_pose():
    s = PhotogrammetrySensor(seed=0)
    with pytest.raises(InvalidInputError, match="T_world_body"):
        s.measure(0.0, np.full((4, 4), np.nan))
    with pytest.raises(InvalidInputError, match="t: must be finite"):
        s.measure(float("nan"), T0)
