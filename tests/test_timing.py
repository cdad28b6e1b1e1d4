import math

import numpy as np
import pytest

from kinematics import Cell, InvalidInputError
from planner.check import ViolationKind
from planner.decompose import rule_based, task_trajectory
from planner.plan import Plan
from planner.timing import TaskSpline, TimingOptions, actuator_limits, actuators_of, sample_check, time_parameterize

from test_decompose import helix_task

CELL = Cell.default()


@pytest.fixture(scope="module")
def plan():
    return time_parameterize(rule_based(helix_task(n=150), CELL), CELL, layup_speed=0.05)


def y_geodesic(phi: float, step: float = 0.002):
    """A 44° geodesic from branch A over the Y-shape's junction (0.3 m, waypoints every ``step``)."""
    from planner.mandrels import YShape
    from planner.paths import geodesic

    Y = YShape()
    p0 = Y.branch_point("A", 0.12, phi)
    n = Y.normal(p0[None])[0]
    up = -Y.axis("A")
    d = math.cos(math.radians(44)) * up + math.sin(math.radians(44)) * np.cross(n, up)
    return Y, geodesic(Y, p0, d, length=0.3, step=step, name=f"y44_{phi:.2f}")


def fd_rates_at_rest(x, dt):
    """Velocity, acceleration of samples x (N, k), held at rest before the first and after the last (test's own)."""
    xp = np.vstack([x[:1], x, x[-1:]])
    v = (xp[1:] - xp[:-1]) / dt
    a = (xp[2:] - 2 * xp[1:-1] + xp[:-2]) / dt**2
    return v, a


def assert_grid_ends_at_rest(p, task):
    dt = p.dt
    assert dt == pytest.approx(0.008, abs=1e-15)
    assert np.abs(np.diff(p.t) - dt).max() < 1e-12                     # uniform to the last sample
    assert p.t[0] == 0.0 and abs(p.t[-1] - (p.n - 1) * dt) < 1e-12
    assert p.s[-1] == task.s[-1] and p.s[0] == 0.0                    # on the course's end
    np.testing.assert_allclose(p.T_mandrel_roller[-1], task.T_mandrel_roller[-1], atol=1e-12)
    np.testing.assert_allclose(p.T_mandrel_roller[0], task.T_mandrel_roller[0], atol=1e-12)
    # at rest: stopping from the last interval's speed within one period keeps the acceleration limits
    x = actuators_of(CELL, p.q, p.theta, p.phi)
    v_lim, a_lim = actuator_limits(CELL)
    assert np.all(np.abs(x[-1] - x[-2]) / dt**2 <= a_lim) and np.all(np.abs(x[1] - x[0]) / dt**2 <= a_lim)
    assert (p.s[-1] - p.s[-2]) / dt < 0.02 * p.meta["timing"]["layup_speed_m_s"]


def test_limits_hold_when_rechecked_by_finite_differences(plan):
    x = actuators_of(CELL, plan.q, plan.theta, plan.phi)
    v_lim, a_lim = actuator_limits(CELL)
    dt = plan.dt
    assert dt == pytest.approx(0.008)
    assert np.all(np.abs(np.diff(x, axis=0) / dt) <= v_lim)
    assert np.all(np.abs(np.diff(x, 2, axis=0) / dt**2) <= a_lim)
    assert np.all(np.diff(plan.s) / dt <= 0.05 * (1 + 1e-6))
    # jerk of the devices that have a jerk limit (cranks, spindle), at rest before and after
    xp = np.vstack([x[:1], x[:1], x, x[-1:], x[-1:]])
    jerk = np.abs(np.diff(xp, 3, axis=0)) / dt**3
    assert np.all(jerk[:, 6:12] <= CELL.platform.params.jerk) and np.all(jerk[:, 12] <= CELL.spindle.jerk)


def test_samples_between_waypoints_are_checked(plan):
    assert plan.feasible is True and plan.check.n_violations == 0


def test_the_grid_ends_on_the_course_end_at_rest(plan):
    assert_grid_ends_at_rest(plan, helix_task(n=150))
    # the stretch to a whole number of periods is less than one period
    tm = plan.meta["timing"]
    assert 1.0 <= tm["stretch"] and tm["duration_s"] == pytest.approx(plan.duration, abs=1e-12)


def test_the_course_is_laid_mostly_at_nominal_speed_and_covers_all_of_it(plan):
    assert plan.s[0] == 0.0 and plan.s[-1] == pytest.approx(0.25, abs=1e-9)
    tm = plan.meta["timing"]
    assert 0.9 < tm["nominal_fraction"] <= 1.0
    # time at 50 mm/s plus a short ramp at each end
    assert 0.25 / 0.05 < tm["duration_s"] < 0.25 / 0.05 + 1.0


def test_planned_roller_pose_follows_the_task_at_every_sample(plan):
    from kinematics.transforms import pose_error
    T = CELL.roller_in_mandrel(plan.q, plan.pose, plan.phi)
    e = pose_error(T, plan.T_mandrel_roller)
    assert np.abs(e).max() < 1e-9
    # and the interpolated task lies on the course: samples at waypoint arclengths equal the waypoints
    task = helix_task(n=150)
    i = np.searchsorted(plan.s, task.s[75])
    assert np.linalg.norm(plan.T_mandrel_roller[i, :3, 3] - task.T_mandrel_roller[75, :3, 3]) < 0.06 * 0.008
    # the smooth task lies on the helix between waypoints (analytic: radius 50 mm), and its frames are
    # orthonormal with z along the inward normal
    p = plan.T_mandrel_roller[:, :3, 3]
    assert np.abs(np.hypot(p[:, 0], p[:, 1]) - 0.05).max() < 1e-7
    R = plan.T_mandrel_roller[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    nrm = -p[:, :2] / np.hypot(p[:, 0], p[:, 1])[:, None]
    assert np.abs(R[:, :2, 2] - nrm).max() < 1e-6


def test_task_spline_is_exact_at_waypoints_and_c2():
    task = helix_task(n=40)
    sp = TaskSpline(task.s, task.T_mandrel_roller)
    np.testing.assert_allclose(sp(task.s), task.T_mandrel_roller, atol=1e-12)
    # second differences of the positions are smooth across a waypoint (no chord corner): the roller's
    # acceleration 1e-5 m either side of waypoint 20 agrees to O(h)
    h = 1e-5
    s0 = task.s[20]
    acc = [(sp([s + h])[0, :3, 3] - 2 * sp([s])[0, :3, 3] + sp([s - h])[0, :3, 3]) / h**2 for s in (s0 - 2 * h, s0 + 2 * h)]
    assert np.linalg.norm(acc[0] - acc[1]) < 0.5   # |p''| = sin²45°/R = 10 m⁻¹ on the helix
    assert np.linalg.norm(acc[0]) == pytest.approx(0.5 ** 2 / 0.05 * 2, rel=0.02)


@pytest.fixture(scope="module")
def wrist_course():
    """A 44° geodesic over the Y-shape junction that passes near the wrist singularity (rule-based)."""
    _, g = y_geodesic(0.0)
    return rule_based(task_trajectory(g), CELL)


def test_the_law_slows_a_stretch_down_and_keeps_every_sample_inside(wrist_course):
    d = wrist_course   # at 100 mm/s the wrist's swing near the junction is over J4/J6 acceleration limits
    plain = time_parameterize(d, CELL, options=TimingOptions(max_rounds=0, layup_speed=0.1))
    slowed = time_parameterize(d, CELL, options=TimingOptions(layup_speed=0.1))
    # without slowing down, samples are over the acceleration limits: reported by joint, sample, time, ratio
    acc = [v for v in plain.check.violations if v.kind is ViolationKind.ACCELERATION]
    assert acc and not plain.feasible
    x = actuators_of(CELL, plain.q, plain.theta, plain.phi)
    _, a = fd_rates_at_rest(x, plain.dt)
    _, a_lim = actuator_limits(CELL)
    names = [f"J{i}" for i in range(1, 7)] + [f"crank{i}" for i in range(1, 7)] + ["spindle"]
    for v in acc:
        k = names.index(v.joint)
        assert v.ratio == pytest.approx(abs(a[v.sample, k]) / a_lim[k], rel=1e-9) and v.ratio > 1
        assert v.time == pytest.approx(plain.t[v.sample], abs=1e-15)
        assert v.joint in v_describe(v) and f"sample {v.sample}" in v_describe(v)
    # slowed down: every sample inside the rate limits (re-derived here), a little slower
    assert slowed.meta["timing"]["rounds"] >= 1 and slowed.meta["timing"]["slowed_length_m"] > 0
    x = actuators_of(CELL, slowed.q, slowed.theta, slowed.phi)
    v_fd, a_fd = fd_rates_at_rest(x, slowed.dt)
    v_lim, a_lim = actuator_limits(CELL)
    assert np.all(np.abs(v_fd) <= v_lim) and np.all(np.abs(a_fd) <= a_lim)
    assert plain.duration < slowed.duration < 1.2 * plain.duration
    kinds = {v.kind for v in slowed.check.violations}
    assert not kinds & {ViolationKind.VELOCITY, ViolationKind.ACCELERATION, ViolationKind.JERK}
    # the course still enters the wrist zone: that no time law can fix, and it is named
    assert ViolationKind.WRIST_ZONE in kinds and not slowed.feasible
    assert_grid_ends_at_rest(slowed, d.task)


def v_describe(v):
    return v.describe()


def test_y_geodesic_over_the_junction_is_feasible_sample_by_sample():
    Y, g = y_geodesic(math.pi / 2)
    assert {"A", "junction", "B"} <= set(Y.region(g.points))
    d = rule_based(task_trajectory(g), CELL)
    p = time_parameterize(d, CELL)
    assert p.feasible, p.check.summary()
    x = actuators_of(CELL, p.q, p.theta, p.phi)
    v_fd, a_fd = fd_rates_at_rest(x, p.dt)
    v_lim, a_lim = actuator_limits(CELL)
    assert np.all(np.abs(v_fd) <= v_lim) and np.all(np.abs(a_fd) <= a_lim)
    assert_grid_ends_at_rest(p, d.task)


def test_sample_check_finds_what_is_written():
    """A plan whose samples jump (a hand-made time law) is infeasible by sample_check, joint named."""
    task = helix_task(n=40)
    d = rule_based(task, CELL)
    n = 30
    t = 0.008 * np.arange(n)
    s = np.linspace(0, task.s[-1], n)                       # 0.25 m in 0.23 s: far over 50 mm/s
    T = np.repeat(task.T_mandrel_roller[:1], n, axis=0)
    q = np.repeat(d.q[:1], n, axis=0)
    q[10:, 3] += 0.08                                        # J4 (DH) steps 0.08 rad in one period
    bad = Plan(t=t, s=s, q=q, pose=np.repeat(d.pose[:1], n, 0), phi=np.zeros(n), theta=np.repeat(d.theta[:1], n, 0),
               T_mandrel_roller=T, meta={})
    chk = sample_check(bad, CELL, layup_speed=0.05)
    assert not chk.feasible
    kinds = {(v.kind, v.joint) for v in chk.violations}
    assert (ViolationKind.VELOCITY, "J4") in kinds and (ViolationKind.LAYUP_SPEED, "roller") in kinds
    vel = [v for v in chk.violations if v.kind is ViolationKind.VELOCITY][0]
    assert vel.sample == 10 and vel.ratio == pytest.approx(0.08 / 0.008 / CELL.robot.limits.velocity[3], rel=1e-9)
    # a non-uniform grid is itself a violation
    t2 = t.copy()
    t2[-1] -= 0.003
    chk2 = sample_check(Plan(t=t2, s=s, q=np.repeat(d.q[:1], n, 0), pose=bad.pose, phi=bad.phi,
                             theta=bad.theta, T_mandrel_roller=T, meta={}), CELL)
    assert any(v.kind is ViolationKind.GRID and v.sample == n - 1 for v in chk2.violations)


def test_plan_round_trips_through_npz_json(plan, tmp_path):
    path = plan.save(tmp_path / "p")
    back = Plan.load(path)
    np.testing.assert_array_equal(back.q, plan.q)
    assert back.meta["timing"]["duration_s"] == plan.meta["timing"]["duration_s"]
    assert back.check == plan.check and back.feasible
    (tmp_path / "p.json").write_text('{"format_version": 99}')
    with pytest.raises(InvalidInputError, match="format_version"):
        Plan.load(tmp_path / "p")


def test_bad_layup_speed():
    with pytest.raises(InvalidInputError, match="layup_speed"):
        time_parameterize(rule_based(helix_task(n=20), CELL), CELL, layup_speed=0.0)


def test_the_time_law_leaves_logging_configuration_to_the_application(plan):
    import logging

    before = list(logging.getLogger("toppra").handlers)
    time_parameterize(rule_based(helix_task(n=60), CELL), CELL, layup_speed=0.05)
    time_parameterize(rule_based(helix_task(n=60), CELL), CELL, layup_speed=0.05)
    assert logging.getLogger("toppra").handlers == before      # no handler added per call


def test_options_and_loose_arguments_are_not_both_accepted():
    """``options`` used to win silently over ``layup_speed=``/``dt=``; now giving both is an error naming them."""
    from kinematics.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="layup_speed=/dt= or options="):
        time_parameterize(None, CELL, layup_speed=0.05, options=TimingOptions())  # type: ignore[arg-type]
