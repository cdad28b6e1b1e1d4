"""A simulated world that is not the model: the perturbed serial arm, the sensor that sees both tool frames,
the serial tool bias the estimator learns, the DPM's limits, the job file's ``truth``."""

import math
from dataclasses import replace

import numpy as np
import pytest

from kinematics.serial import SerialRobot
from kinematics.tracking import PhotogrammetrySensor
from kinematics.transforms import inv_T, make_T, pose_error, so3_exp
from planner.jobs import JobFileError, parse_job
from planner.online import NoCorrection, QpOffsets, RuleBasedOffsets
from planner.online.compensation import ToolFrameEstimator
from planner.scenarios import crop_plan
from planner.simulate import SimOptions, Truth, perturbed_robot, simulate
from planner.simulate.simulator import ROBOT_LENGTH_ERROR_MM, ROBOT_OFFSET_ERROR_DEG


@pytest.fixture(scope="module")
def plan(wrist_dip_plan):
    return crop_plan(wrist_dip_plan, 0, 300)


# ------------------------------------------------------------------ the truth robot
def test_zero_perturbation_is_the_model_exactly(cell):
    real = perturbed_robot(cell.robot, seed=3, length_mm=(0.0, 0.0), offset_deg=(0.0, 0.0))
    q = cell.robot.random_q(50, np.random.default_rng(0))
    assert np.array_equal(real.fk(q), cell.robot.fk(q))


def test_the_truth_robot_differs_from_the_model_by_its_perturbation(cell):
    real = perturbed_robot(cell.robot, seed=1)
    P, R = cell.robot.params, real.params
    da = np.r_[R.a[:4] - P.a[:4], R.d[[0, 3, 5]] - P.d[[0, 3, 5]]] * 1e3
    lo, hi = ROBOT_LENGTH_ERROR_MM
    assert np.all((np.abs(da) >= lo - 1e-9) & (np.abs(da) <= hi + 1e-9))
    doff = np.degrees(R.theta_offset - P.theta_offset)
    lo, hi = ROBOT_OFFSET_ERROR_DEG
    assert np.all((np.abs(doff) >= lo - 1e-12) & (np.abs(doff) <= hi + 1e-12))
    # the structural zeros of a spherical wrist stay
    assert R.a[4] == R.a[5] == R.d[1] == R.d[2] == R.d[4] == 0.0 and np.array_equal(R.alpha, P.alpha)
    # FK differs: at least the length error, at most the sum of all errors with their lever arms (2 m reach)
    q = cell.robot.random_q(200, np.random.default_rng(1))
    e = np.linalg.norm(pose_error(cell.robot.fk(q), real.fk(q))[:, :3], axis=1)
    bound = np.abs(da).sum() * 1e-3 + np.radians(np.abs(doff)).sum() * 2.0
    assert e.max() <= bound and np.median(e) > 1e-4
    # the same seed gives the same arm; another seed another
    assert np.array_equal(perturbed_robot(cell.robot, seed=1).params.a, R.a)
    assert not np.array_equal(perturbed_robot(cell.robot, seed=2).params.a, R.a)


def test_the_uncalibrated_truth_has_a_perturbed_robot_and_the_log_sees_it(cell, plan):
    """The controller keeps the nominal IK: with an exact plant the joints follow the plan, and the logged
    relative error is the real arm's (recomputed here with the truth robot's FK)."""
    truth = Truth.uncalibrated(cell)
    assert isinstance(truth.robot, SerialRobot) and truth.robot.params.name.endswith("uncalibrated")
    only_robot = Truth("robot", robot=truth.robot)
    opt = SimOptions(noise_std=0.0, dropout_prob=0.0, target_visibility=1.0, platform_feedforward=True,
                     serial_feedforward=1.0, max_cycles=120)
    r = simulate(cell, plan, NoCorrection(), options=opt, truth=only_robot)
    L = r.log
    n = L.length
    q = cell.robot.dh_from_controller(L.J[:n])
    assert np.abs(L.J[1:n] - L.J_plan[1:n]).max() < 1e-9           # nominal IK of the plan's own targets
    T_real = cell.T_world_robot @ truth.robot.fk(q) @ cell.T_flange_roller
    T_mr = inv_T(cell.T_world_mandrel(L.pose[:n], L.phi[:n])) @ T_real
    e = pose_error(T_mr, plan.T_mandrel_roller[:n])
    assert np.allclose(e, L.rel_err[:n], atol=1e-12)
    assert np.linalg.norm(e[:, :3], axis=1).min() > 1e-4           # the model error shows


# ------------------------------------------------------------------ the sensor of two frames
def test_the_sensor_sees_both_tool_frames_in_the_same_frame():
    Ta = make_T(so3_exp([0.1, 0.0, 0.2]), [1.0, 0.5, 0.3])
    Tb = make_T(so3_exp([0.0, -0.3, 0.1]), [1.2, -0.4, 0.9])
    s = PhotogrammetrySensor(noise_std=0.0, seed=0)
    got = [s.measure_pair(k * 0.008, Ta, Tb) for k in range(100)]
    pairs = [(a, b) for a, b in got if a is not None or b is not None]
    assert len(pairs) >= 20
    for a, b in pairs:
        assert a is not None and b is not None and a.stamp == b.stamp
        assert np.allclose(a.T, Ta, atol=1e-9) and np.allclose(b.T, Tb, atol=1e-9)
    # with noise: each within a few sigma of its body; the single-body stream is unchanged by the pair API
    s1 = PhotogrammetrySensor(seed=4, dropout_prob=0.2, target_visibility=0.8)
    s2 = PhotogrammetrySensor(seed=4, dropout_prob=0.2, target_visibility=0.8)
    for k in range(200):
        m1 = s1.measure(k * 0.008, Ta)
        m2, none = s2.measure_pair(k * 0.008, Ta, None)
        assert none is None and (m1 is None) == (m2 is None)
        if m1 is not None:
            assert np.array_equal(m1.T, m2.T)


def test_the_simulator_hands_the_serial_frame_to_the_corrector(cell, plan):
    truth = Truth.uncalibrated(cell)
    opt = SimOptions(noise_std=0.0, dropout_prob=0.0, target_visibility=1.0, max_cycles=60)
    r = simulate(cell, plan, NoCorrection(), options=opt, truth=truth, record=True)
    frames = [m for m in r.measurements if m.serial_frame is not None]
    assert len(frames) >= 5
    for m in frames:
        k = round(m.serial_frame.stamp / plan.dt)
        q = cell.robot.dh_from_controller(r.log.J[k])
        T = cell.T_world_robot @ truth.robot.fk(q) @ cell.T_flange_roller
        assert np.allclose(m.serial_frame.T, T, atol=1e-9)
    off = simulate(cell, plan, NoCorrection(), options=replace(opt, see_serial=False), record=True)
    assert all(m.serial_frame is None for m in off.measurements)


# ------------------------------------------------------------------ the serial tool bias
def test_the_tool_frame_estimator_learns_a_constant_error_and_gates_outliers():
    est = ToolFrameEstimator(0.008, delay=1)
    T_cmd = make_T(so3_exp([0.2, -0.1, 0.3]), [0.9, 0.1, 0.6])
    est.reset_frames(T_cmd, 0)
    dw, dp = np.array([0.0, 0.0008, -0.0005]), np.array([4e-4, -6e-4, 5e-4])
    T_true = make_T(so3_exp(dw) @ T_cmd[:3, :3], T_cmd[:3, 3] + dp)
    for k in range(1, 150):
        est.push_command(k, T_cmd)
        assert est.feed(T_true, (k - 1) * 0.008, k)
    assert np.allclose(est.bias, np.r_[dp, dw], atol=1e-9)
    out = np.eye(4)
    assert np.abs(pose_error(est.estimate(400, out), T_true)).max() < 1e-9
    # removing the bias from a target lands the biased tool on it
    target = make_T(so3_exp([0.1, 0.1, 0.1]), [1.0, 0.0, 0.5])
    cmd = est.remove_bias(target, np.eye(4))
    assert np.abs(pose_error(est.apply_bias(cmd, np.eye(4)), target)).max() < 1e-12
    bad = T_true.copy()
    bad[:3, 3] += 0.01
    est.push_command(150, T_cmd)
    assert not est.feed(bad, 149 * 0.008, 150)
    assert not est.feed(T_true, 149 * 0.008, 150)            # the same stamp again


def _rel_mm(log):
    n = log.length
    return np.linalg.norm(log.rel_err[:n, :3], axis=1) * 1e3


@pytest.mark.slow
@pytest.mark.parametrize("policy", [RuleBasedOffsets, QpOffsets])
def test_a_constant_serial_tool_error_is_learnt(cell, plan, policy):
    """The real arm's base 1.56 mm / 1 mrad off its model (a tool error in the world, near constant), noise,
    2 % dropouts and a 0.5 s blackout: after 1 s the correcting policy's relative error (p95) is < 20 % of
    the uncorrected one (its median) — learnt from the serial tool frame alone (the platform is its model)."""
    P = cell.robot.params
    T0 = make_T(so3_exp([0.0, 0.0, 0.001]), [0.9e-3, -0.9e-3, 0.9e-3]) @ P.T_base_0
    truth = Truth("serial-error", robot=SerialRobot(replace(P, T_base_0=T0)), blackout=(1.6, 2.1))
    out = {}
    for pol in (NoCorrection, policy):
        r = simulate(cell, plan, pol(), seed=3, truth=truth)
        assert r.metrics.completed, (pol.__name__, r.fault)
        L = r.log
        out[pol.name] = _rel_mm(L)[L.t[:L.length] >= 1.0]
        if pol is not NoCorrection:
            s = r.corrector.estimator.serial
            assert s.accepted > 0.8 * (s.accepted + s.rejected)
    base = float(np.median(out["none"]))
    assert base > 1.0
    assert float(np.percentile(out[policy().name], 95)) < 0.2 * base


# ------------------------------------------------------------------ the DPM
class _JumpOffset:
    """A point-to-point policy that asks for a 20 mm platform offset at once (the corrector's mover shapes it
    within the platform's rates, faster than the DPM's assumed correction rate)."""

    name, compensate, tracking, uses_estimate = "jump", True, False, False

    def bind(self, cell, data, dt):
        pass

    def reset(self, state):
        pass

    def decide(self, state):
        from planner.online.policy import PolicyOutput

        return PolicyOutput(np.r_[0.02, 0.0, 0.0, 0.0, 0.0, 0.0], np.zeros(6))


def test_the_dpm_clips_the_correction_and_says_so(cell, plan):
    step, size = (0.2e-3, math.radians(0.05)), (5e-3, math.radians(1.0))
    opt = SimOptions(noise_std=0.0, dropout_prob=0.0, target_visibility=1.0, dpm_max_step=step,
                     dpm_max_correction=size, max_cycles=200)
    r = simulate(cell, plan, _JumpOffset(), options=opt)
    L = r.log
    n = L.length
    asked, applied = L.correction[1:n], L.correction_applied[1:n]
    clipped = L.dpm_clipped[1:n]
    assert clipped.any() and not clipped.all()
    # never beyond the limits, recomputed from the log
    assert np.linalg.norm(applied[:, :3], axis=1).max() <= size[0] * (1 + 1e-9)
    assert np.linalg.norm(applied[:, 3:], axis=1).max() <= size[1] * (1 + 1e-9)
    d = np.diff(L.correction_applied[:n], axis=0)
    assert np.linalg.norm(d[:, :3], axis=1).max() <= step[0] * (1 + 1e-9)
    # where it did not clip the arm got what it asked for; where it clipped, less
    assert np.allclose(asked[~clipped], applied[~clipped], atol=1e-12)
    assert np.all(np.linalg.norm(applied[clipped] - asked[clipped], axis=1) > 1e-12)
    # with the default limits the same move is not clipped in size and the platform offset reaches 20 mm
    free = simulate(cell, plan, _JumpOffset(), options=replace(opt, dpm_max_step=None, dpm_max_correction=None))
    assert not free.log.dpm_clipped.any()
    assert float(np.percentile(_rel_mm(L), 95)) > float(np.percentile(_rel_mm(free.log), 95))


# ------------------------------------------------------------------ the job file's truth
JOB = """
name = "t"
{truth}
[mandrel]
kind = "cylinder"
radius = 150
length = 600
[[plies]]
name = "p"
angle = 0
courses = 1
"""


def test_the_job_file_chooses_the_truth():
    assert parse_job(JOB.format(truth="")).spec.truth == "calibrated"
    assert parse_job(JOB.format(truth='truth = "uncalibrated"')).spec.truth == "uncalibrated"
    with pytest.raises(JobFileError, match="truth") as e:
        parse_job(JOB.format(truth='truth = "perfect"'))
    assert "calibrated" in str(e.value) and "uncalibrated" in str(e.value)
