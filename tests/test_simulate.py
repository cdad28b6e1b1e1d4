"""planner.simulate: the closed loop — exact compensation without noise, determinism, the sensor's rate,
the logged signals."""

import math

import numpy as np
import pytest

from kinematics.transforms import pose_error
from planner.online import NoCorrection, PolicyOutput, RuleBasedOffsets
from planner.scenarios import crop_plan
from planner.simulate import SimOptions, simulate

EXACT = SimOptions(noise_std=0.0, dropout_prob=0.0, target_visibility=1.0, platform_feedforward=True,
                   serial_feedforward=1.0)


class KnownOffset:
    """Moves the platform to a fixed offset (a straight, jerk-limited move) and holds it."""

    name = "known_offset"
    compensate = True
    tracking = False
    uses_estimate = False

    def __init__(self, offset):
        self.offset = np.asarray(offset, float)

    def bind(self, cell, data, dt):
        # the policy's target is an offset relative to the plan's pose (here: home, a stationary plan)
        from kinematics.transforms import T_from_pose, inv_T, pose_from_T

        home = np.asarray(cell.pose_home, float)
        self.target = pose_from_T(inv_T(T_from_pose(home)) @ T_from_pose(home + self.offset))

    def reset(self, state):
        pass

    def decide(self, state):
        return PolicyOutput(self.target, np.zeros(6), "offset")


@pytest.fixture(scope="module")
def plan(wrist_dip_plan):
    return crop_plan(wrist_dip_plan, 0, 500)


def test_compensation_keeps_the_roller_on_the_plan_exactly_without_noise(cell, plan):
    off = np.r_[0.003, -0.002, 0.001, math.radians(1.0), math.radians(-1.5), math.radians(0.5)]
    r = simulate(cell, plan, KnownOffset(off), options=EXACT)
    assert r.metrics.completed
    assert np.allclose(r.log.trimmed("pose")[-1], np.asarray(cell.pose_home) + off, atol=1e-9)
    assert r.metrics.max_platform_offset_rot > math.radians(1.5)
    # while the platform moves by the known offset the roller stays on the planned path
    assert r.metrics.max_rel_pos_err < 1e-7 and r.metrics.max_rel_rot_err < 1e-7


def test_with_noise_the_error_is_the_sensor_s(cell, plan):
    off = np.r_[0.0, 0.0, 0.0, 0.0, math.radians(1.0), 0.0]
    r = simulate(cell, plan, KnownOffset(off), seed=3, options=SimOptions(platform_feedforward=True))
    # C-Track noise (0.085 mm volumetric) through the low-pass bias: tens of micrometres, not more
    assert 1e-6 < r.metrics.rms_sync_err < 1e-4


def test_deterministic_for_a_seed(cell, plan):
    a = simulate(cell, plan, RuleBasedOffsets(), seed=7)
    b = simulate(cell, plan, RuleBasedOffsets(), seed=7)
    c = simulate(cell, plan, RuleBasedOffsets(), seed=8)
    assert np.array_equal(a.log.trimmed("rel_err"), b.log.trimmed("rel_err"))
    assert np.array_equal(a.log.trimmed("J"), b.log.trimmed("J"))
    assert not np.array_equal(a.log.trimmed("rel_err"), c.log.trimmed("rel_err"))


def test_sensor_rate_latency_and_dropouts(cell, plan):
    opt = SimOptions(dropout_prob=0.2, target_visibility=1.0)
    r = simulate(cell, plan, NoCorrection(), seed=0, options=opt)
    n_frames = int(r.log.sensor_ok.sum())
    expected = (plan.duration - 1 / 29.0) * 29.0 * 0.8        # one frame of latency
    assert abs(n_frames - expected) < 4 * math.sqrt(expected * 0.2) + 2


def test_logged_relative_error_is_the_pose_error(cell, plan):
    r = simulate(cell, plan, RuleBasedOffsets(), seed=0)
    L = r.log
    for k in (0, 100, L.length - 1):
        q = cell.robot.dh_from_controller(L.J[k])
        e = pose_error(cell.roller_in_mandrel(q, L.pose[k], L.phi[k]), plan.T_mandrel_roller[k])
        assert np.allclose(e, L.rel_err[k], atol=1e-12)


def test_the_uncalibrated_truth_is_not_the_model(cell):
    """Truth.uncalibrated: the per-leg lengths of Tables 5-1/5-2 around the model's (the model has their
    average); the same cranks put the real top millimetres away from the model's fk."""
    from planner.simulate import Truth

    t = Truth.uncalibrated(cell)
    P, R = cell.platform.params, t.platform.params
    dL = (np.asarray(R.L) - np.asarray(P.L)) * 1e3
    L = np.array([159.396, 166.861, 162.066, 165.651, 163.263, 165.105])        # Table 5-1 [mm]
    r = np.array([38.037, 37.530, 39.230, 39.024])                                # Table 5-2, legs 2..5
    assert dL == pytest.approx(L - L.mean(), abs=1e-9)
    assert (np.asarray(R.r) - np.asarray(P.r))[1:5] * 1e3 == pytest.approx(r - r.mean(), abs=1e-9)
    th = cell.platform.ik(cell.pose_home)
    err = np.abs(t.platform.fk(th, guess=cell.pose_home) - cell.pose_home)
    assert 1e-3 < err[:3].max() < 2e-2
    with pytest.raises(Exception, match="truth"):
        Truth.named("perfect", cell)


def test_simulate_cli_takes_the_truth(tmp_path, plan):
    import json

    from typer.testing import CliRunner

    from planner.cli import app

    p = crop_plan(plan, 0, 120)
    p.save(tmp_path / "short.npz")
    runner = CliRunner()
    r = runner.invoke(app, ["simulate", str(tmp_path / "short.npz"), "--truth", "uncalibrated", "--policy", "qp",
                            "--json", "-q"])
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["truth"] == "uncalibrated" and res["results"][0]["truth"] == "uncalibrated"
    bad = runner.invoke(app, ["simulate", str(tmp_path / "short.npz"), "--truth", "perfect", "--json", "-q"])
    assert bad.exit_code == 2 and "truth" in bad.stdout
