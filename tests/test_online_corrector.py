"""planner.online.corrector: the cell controller's API — limits under any input (property test),
bad input, determinism, typed construction errors."""

import math

import numpy as np
import pytest

from kinematics.errors import InvalidInputError
from kinematics.tracking import Measurement as Frame
from kinematics.transforms import T_from_pose, make_T, so3_exp
from planner.online import Measurement, NoCorrection, OnlineCorrector, QpOffsets, RuleBasedOffsets, Status
from planner.scenarios import crop_plan


@pytest.fixture(scope="module")
def plan(wrist_dip_plan):
    return crop_plan(wrist_dip_plan, 0, 1400)


def _random_measurement(rng, cell, plan, k, corr):
    """A random state: serial joints near (or far from) the plan, random cranks, and a sensor frame that
    may be missing, late, from the future, an outlier or NaN."""
    u = rng.random()
    q = plan.q[min(k, plan.n - 1)] + rng.normal(scale=0.002 if u < 0.7 else 0.3, size=6)
    if rng.random() < 0.02:
        q[rng.integers(6)] = np.nan
    theta = None if rng.random() < 0.3 else rng.uniform(-1.0, 1.0, 6)
    frame = None
    f = rng.random()
    if f < 0.6:
        T = cell.T_world_platform @ T_from_pose(corr.state.pose_cmd)
        stamp = (k - rng.integers(0, 6)) * plan.dt
        if f < 0.1:
            T = T @ make_T(so3_exp(rng.normal(size=3) * 0.05), rng.normal(size=3) * 0.01)   # outlier
        elif f < 0.15:
            stamp = (k + 50) * plan.dt                                                      # future
        elif f < 0.2:
            stamp = (k - 500) * plan.dt                                                     # very late
        elif f < 0.22:
            T = np.full((4, 4), np.nan)
        frame = Frame(T, stamp, 8, 1e-5, np.eye(6) * 1e-10)
    phi = float(rng.normal(scale=0.01)) if rng.random() > 0.01 else math.inf
    return Measurement(k * plan.dt, q, phi, theta, frame)


class _World:
    """A crude plant for the property test: the robot and the platform reach the last command (plus noise),
    the real platform is 2 mm / 0.003 rad off its model; the sensor's frames come with every fault."""

    def __init__(self, cell, plan, rng):
        self.cell, self.plan, self.rng = cell, plan, rng
        self.err = make_T(so3_exp([0.0, 0.003, 0.0]), [0.002, -0.001, 0.0])
        self.frozen = None
        self.last_stamp = 0.0

    def measurement(self, i, t, cmd, q_cmd):
        rng, cell, plan = self.rng, self.cell, self.plan
        k = min(i, plan.n - 1)
        q = q_cmd + rng.normal(scale=2e-5, size=6)
        theta = cell.platform.ik(cmd.platform_pose) + rng.normal(scale=2e-5, size=6)
        phi = float(plan.phi[k])
        u = rng.random()
        if u < 0.01:
            q = q.copy()
            q[rng.integers(6)] = np.nan                                   # NaN encoder
        elif u < 0.02:
            q = q + rng.normal(scale=0.3, size=6)                          # huge jump
        elif u < 0.025:
            q = cell.robot.controller_from_dh(q)                           # controller convention
        elif u < 0.03:
            phi += 3.0                                                     # spindle glitch
        elif u < 0.035:
            theta = theta + 0.5                                            # crank jump
        if rng.random() < 0.2:
            theta = None
        frame = None
        f = rng.random()
        T_true = cell.T_world_platform @ T_from_pose(cmd.platform_pose) @ self.err
        stamp = max(t - plan.dt * rng.integers(0, 4), 0.0)
        if f < 0.5:
            T = T_true @ make_T(so3_exp(rng.normal(scale=3e-5, size=3)), rng.normal(scale=3e-5, size=3))
            if f < 0.05:
                T = T @ make_T(so3_exp(rng.normal(size=3) * 0.05), rng.normal(size=3) * 0.01)   # outlier
            elif f < 0.08:
                stamp = t + 50 * plan.dt                                                     # future
            elif f < 0.11:
                stamp = self.last_stamp                                                      # duplicate stamp
            elif f < 0.13:
                stamp = t - 500 * plan.dt                                                    # very late
            elif f < 0.15:
                T = np.full((4, 4), np.nan)
            elif f < 0.2 and self.frozen is not None:
                T = self.frozen                                                              # frozen sensor
            if self.frozen is None or rng.random() < 0.05:
                self.frozen = T
            self.last_stamp = stamp
            frame = Frame(T, stamp, 8, 1e-5, np.eye(6) * 1e-9)
        return Measurement(t, q, phi, theta, frame)


def _independent_checks(cell, cmd, q_prev, theta_prev, cycles):
    """The supervisor's checks recomputed here from the robot's and the platform's own kinematics (the
    simulator controller's nearest IK, platform.ik, its discriminants); returns the command's DH joints."""
    from constraints.safe_set import SUPERVISOR as S
    from planner.simulate import nearest_ik

    robot, P = cell.robot, cell.platform
    dt = 0.008
    assert np.all(np.isfinite(cmd.T_robot_flange)) and np.all(np.isfinite(cmd.platform_pose))
    q = nearest_ik(robot, cmd.T_robot_flange, q_prev)                              # reachable: raises if not
    assert np.allclose(robot.fk(q), cmd.T_robot_flange, atol=1e-9)
    J, J_prev = robot.controller_from_dh(q), robot.controller_from_dh(q_prev)
    lim = robot.limits
    assert np.all(J >= lim.lower + S.joint_margin - 1e-9) and np.all(J <= lim.upper - S.joint_margin + 1e-9)
    assert np.all(np.abs(J - J_prev) <= lim.velocity * dt * cycles + 1e-9)            # joint rates
    assert abs(J[4]) >= S.wrist_margin - 1e-9                                        # outside the wrist zone
    th = P.ik(cmd.platform_pose)
    assert np.allclose(th, cmd.platform_theta, atol=1e-9)
    assert np.abs(th).max() <= P.params.theta_limit - S.crank_margin + 1e-9          # crank range
    assert np.abs(th - theta_prev).max() <= P.params.velocity * dt * cycles + 1e-9    # crank rates
    det = P.ik_detail(cmd.platform_pose)                                              # leg tangency
    assert np.all(np.sqrt(np.maximum(det.discriminant, 0.0)) / P.params.L >= S.min_tangency - 1e-9)
    return q


@pytest.mark.slow
@pytest.mark.parametrize("policy,cycles", [(QpOffsets, 10_000), (RuleBasedOffsets, 3_000), (NoCorrection, 1_000)])
def test_every_command_passes_the_supervisor_s_checks_recomputed_independently(cell, plan, policy, cycles):
    """Random cycles (NaN, huge jumps, controller-convention joints, spindle glitches, crank jumps, dropouts,
    outliers, late / duplicate / future stamps, a frozen sensor, time jumps, duplicate times, ``None``, skipped
    cycles): every command that leaves the corrector passes the safe set's checks, recomputed here."""
    rng = np.random.default_rng(123)
    corr = OnlineCorrector(cell, plan, policy())
    world = _World(cell, plan, rng)
    statuses = {s: 0 for s in Status}
    i, q_prev, theta_prev, i_prev, cmd = 0, plan.q[0].copy(), cell.platform.ik(plan.pose[0]), -1, corr.last
    for _ in range(cycles):
        if i >= plan.n - 2:
            corr.reset()
            world = _World(cell, plan, rng)
            i, q_prev, theta_prev, i_prev, cmd = 0, plan.q[0].copy(), cell.platform.ik(plan.pose[0]), -1, corr.last
        u = rng.random()
        t = i * plan.dt
        if u < 0.01:
            t += float(rng.choice([1.0, -1.0, -t - 0.5]))                 # time jumps, negative time
        elif u < 0.02:
            t = (i - 1) * plan.dt                                          # duplicate time
        m = world.measurement(i, t, cmd, q_prev)
        cmd = corr.step(None if rng.random() < 0.003 else m)
        statuses[cmd.status] += 1
        if cmd.status != Status.BAD_INPUT:
            q_prev = _independent_checks(cell, cmd, q_prev, theta_prev, max(i - i_prev, 1))
            theta_prev = cmd.platform_theta.copy()
            i_prev = i
            i += 1 if rng.random() > 0.01 else 2                           # a missed cycle now and then
        else:
            i += 1
    assert statuses[Status.BAD_INPUT] > 0.02 * cycles
    assert statuses[Status.OK] > 0.3 * cycles


def test_bad_input_repeats_the_last_command(cell, plan):
    corr = OnlineCorrector(cell, plan, RuleBasedOffsets())
    good = corr.step(Measurement(0.0, plan.q[0], 0.0, None, None))
    bad = corr.step(Measurement(0.008, np.r_[plan.q[1][:5], np.nan], 0.0, None, None))
    assert bad.status == Status.BAD_INPUT
    assert np.array_equal(bad.platform_pose, good.platform_pose)
    assert np.array_equal(bad.T_robot_flange, good.T_robot_flange)
    assert corr.step(Measurement(0.008, plan.q[:2], 0.0, None, None)).status == Status.BAD_INPUT   # shape


def test_no_correction_commands_the_plan(cell, plan):
    corr = OnlineCorrector(cell, plan, NoCorrection())
    for k in range(501):             # consecutive cycles (a time jump is BAD_INPUT)
        cmd = corr.step(Measurement(k * plan.dt, plan.q[k], 0.0, None, None))
        if k not in (0, 10, 500):
            continue
        assert cmd.status == Status.OK
        assert np.allclose(cmd.T_robot_flange, corr.data.T_robot_flange[k + 1])
        assert np.allclose(cmd.correction, 0.0)
        assert np.allclose(cmd.platform_pose, plan.pose[k + 1])


def test_deterministic(cell, plan):
    def run():
        corr = OnlineCorrector(cell, plan, QpOffsets())
        rng = np.random.default_rng(9)
        out = []
        for k in range(300):
            m = _random_measurement(rng, cell, plan, k, corr)
            c = corr.step(m)
            out.append(np.r_[c.platform_pose, c.T_robot_flange.ravel(), float(c.status)])
        return np.array(out)
    a, b = run(), run()
    assert np.array_equal(a, b)


def test_typed_construction_errors(cell, plan):
    with pytest.raises(InvalidInputError, match="policy"):
        OnlineCorrector(cell, plan, object())
    with pytest.raises(InvalidInputError, match="plan"):
        OnlineCorrector(cell, crop_plan(plan, 0, 1), NoCorrection())
