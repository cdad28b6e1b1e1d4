"""The SE(3) Kalman filter for the 29 Hz stream."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from kinematics.errors import InvalidInputError
from kinematics.pose_filter import PoseFilter, RawPoseHold
from kinematics.tracking import Measurement, PhotogrammetrySensor
from kinematics.transforms import T_from_pose, make_T, pose_error, so3_exp

P0 = np.array([0.1, -0.2, 0.15])
R0 = T_from_pose([0, 0, 0, 0.4, -0.2, 0.3])[:3, :3]


def _motion(t, v=(0.01, -0.02, 0.005), w=(0.3, -0.5, 1.2), a=(0.0, 0.0, 0.0), alpha=(0.0, 0.0, 0.0)):
    """Analytic motion: constant (angular) acceleration about fixed world axes when alpha || w or zero."""
    v, w, a, alpha = map(np.asarray, (v, w, a, alpha))
    return make_T(so3_exp(w * t + 0.5 * alpha * t * t) @ R0, P0 + v * t + 0.5 * a * t * t)


@pytest.mark.parametrize("model", ["cv", "ca"])
def test_exact_motion_is_predicted_through_a_dropout(model):
    """Noise-free constant-velocity motion (and constant acceleration for "ca"): after convergence the
    prediction across a 0.5 s gap is exact, including a rotation of 0.7 rad."""
    kw = {"a": (0.02, 0.0, -0.01)} if model == "ca" else {}
    f = PoseFilter(model=model, meas_std=(1e-7, 1e-6))
    for k in range(120):
        t = k / 29.0
        f.update(_motion(t, **kw), t, np.diag([1e-14] * 3 + [1e-12] * 3))
    t_end = 119 / 29.0
    for dt in (0.1, 0.5):
        est = f.estimate(t_end + dt)
        e = pose_error(_motion(t_end + dt, **kw), est.T)
        assert np.linalg.norm(e[:3]) < 2e-6 and np.linalg.norm(e[3:]) < 2e-5
        assert est.age == pytest.approx(dt) and est.valid
    assert np.allclose(
        f.estimate(t_end).twist,
        np.r_[[0.01, -0.02, 0.005], [0.3, -0.5, 1.2]]
        + (np.r_[[0.02, 0.0, -0.01], [0, 0, 0]] * t_end if model == "ca" else 0),
        atol=1e-4,
    )


def test_covariance_grows_in_a_dropout():
    f = PoseFilter()
    s = PhotogrammetrySensor(seed=0, latency_frames=0)
    for k in range(30):
        f.feed(s.capture(k / 29.0, _motion(k / 29.0)))
    tr = [np.trace(f.estimate(29 / 29.0 + dt).cov[:3, :3]) for dt in (0.0, 0.1, 0.3, 0.5)]
    assert all(b > a for a, b in itertools.pairwise(tr))
    assert not f.estimate(29 / 29.0 + 1.5).valid


def test_static_body_noise_is_averaged():
    """With little process noise the filter averages a static body's frames (error ~ 1/sqrt(frames))."""
    s = PhotogrammetrySensor(seed=1, latency_frames=0)
    T = _motion(0.0)
    f = PoseFilter(model="cv", accel_noise=1e-6, angular_accel_noise=1e-5)
    raw, filt = [], []
    for k in range(200):
        m = s.capture(k / 29.0, T)
        f.feed(m)
        if k >= 50:
            raw.append(pose_error(T, m.T)[:3])
            filt.append(pose_error(T, f.estimate(m.stamp).T)[:3])
    assert np.sqrt(np.mean(np.square(raw))) > 4.0 * np.sqrt(np.mean(np.square(filt)))
    assert np.trace(f.estimate(199 / 29.0).cov[:3, :3]) < np.trace(m.cov[:3, :3]) / 20


def _trajectory(t):
    w = 2 * np.pi
    return T_from_pose(
        [
            0.010 * np.sin(w * 0.2 * t),
            0.008 * np.sin(w * 0.15 * t + 1.0),
            0.15 + 0.005 * np.sin(w * 0.25 * t),
            0.05 * np.sin(w * 0.2 * t),
            0.03 * np.sin(w * 0.3 * t),
            0.04 * np.cos(w * 0.1 * t),
        ]
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_filter_beats_raw_stream_at_equal_delay(seed):
    """Every 8 ms, both streams compared with the truth at t - latency: RMS >= 2x lower, with 5 % frame loss
    and blackouts of 0.5 s and 0.3 s."""
    sensor = PhotogrammetrySensor(seed=seed, dropout_prob=0.05, blackouts=((2.0, 2.5), (4.0, 4.3)))
    f, h = PoseFilter(), RawPoseHold()
    d = sensor.latency
    ef, er = [], []
    for k in range(int(6.0 / 0.008)):
        t = k * 0.008
        m = sensor.measure(t, _trajectory(t))
        if m is not None:
            f.feed(m)
            h.feed(m)
        if t < 1.0:
            continue
        ref = _trajectory(t - d)
        ef.append(pose_error(ref, f.estimate(t - d).T)[:3])
        er.append(pose_error(ref, h.estimate(t).T)[:3])
    assert np.sqrt(np.mean(np.sum(np.square(er), 1))) >= 2.0 * np.sqrt(np.mean(np.sum(np.square(ef), 1)))


def test_gate_rejects_a_jump_then_reinitialises():
    f = PoseFilter(max_rejects=3)
    cov = np.diag([1e-10] * 3 + [1e-8] * 3)
    T = _motion(0.0, v=(0, 0, 0), w=(0, 0, 0))
    for k in range(20):
        assert f.update(T, k / 29.0, cov)
    jumped = T.copy()
    jumped[0, 3] += 5e-3
    assert not f.update(jumped, 20 / 29.0, cov)
    assert np.linalg.norm(f.estimate(20 / 29.0).T[:3, 3] - T[:3, 3]) < 1e-5
    assert not f.update(jumped, 21 / 29.0, cov)
    assert f.update(jumped, 22 / 29.0, cov)  # third in a row: the body really moved
    assert np.allclose(f.estimate(22 / 29.0).T, jumped, atol=1e-9)
    assert f.rejected == 3


def test_raw_hold_and_uninitialised():
    f, h = PoseFilter(), RawPoseHold()
    assert not f.estimate(0.0).valid and not h.estimate(0.0).valid and not f.initialized
    m = Measurement(_motion(0.0), 0.5, 8, 1e-5, np.eye(6) * 1e-10)
    h.feed(m)
    e = h.estimate(0.6)
    assert np.array_equal(e.T, m.T) and e.age == pytest.approx(0.1) and e.valid


def test_bad_input():
    with pytest.raises(InvalidInputError, match="model"):
        PoseFilter(model="kalman")
    with pytest.raises(InvalidInputError, match="accel_noise"):
        PoseFilter(accel_noise=-1.0)
    f = PoseFilter()
    f.update(_motion(0.0), 1.0)
    with pytest.raises(InvalidInputError, match="stamp: 0.5 is before"):
        f.update(_motion(0.0), 0.5)
    with pytest.raises(InvalidInputError, match="T_meas"):
        f.update(np.full((4, 4), np.nan), 2.0)
    with pytest.raises(InvalidInputError, match="cov"):
        f.update(_motion(0.0), 2.0, np.eye(3))
    with pytest.raises(InvalidInputError, match="stamp: must be finite"):
        f.update(_motion(0.0), math.nan)
