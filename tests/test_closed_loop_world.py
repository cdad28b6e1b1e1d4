"""The issue's last must-show on a reduced grid that covers the cases that failed it (issue 13): with the
uncalibrated truth (Tables 5-1/5-2 platform, a perturbed serial arm, a serial servo whose feed-forward is not
ideal) the QP completes the course with the relative pose error's p95 within 3x the sensor's noise floor —
the demo job's second course (planned with J5 at the NLP's margin, cranks near their range) at 50 mm/s, Test
One and Test Two at 80 mm/s — and it stays there with a serial servo lagging its command (feed-forward gain
0.9, the demo's third course at 80 mm/s). The error is recomputed here from the log's real poses (the truth
arm's FK of the logged joints on the logged real platform pose), not taken from ``rel_err``."""

import dataclasses

import numpy as np
import pytest

from experiments.closed_loop import NOISE_FLOOR_MM, SETTLE_S
from kinematics.cell import Cell
from kinematics.transforms import inv_T
from planner.online import QpOffsets
from planner.scenarios import JOINT_LIMIT, WRIST_DIP, course_plan
from planner.simulate import SimOptions, Truth, simulate

BOUND_MM = 3.0 * NOISE_FLOOR_MM


@pytest.fixture(scope="module")
def demo():
    """The demo job's cell and its courses' decompositions (planned once)."""
    from experiments.closed_loop import ROOT
    from planner.jobs import load_job
    from planner.pipeline import plan_job

    planned = plan_job(load_job(ROOT / "examples/jobs/demo.toml"))
    return planned.cell, [pc.decomposition for pc in planned.courses]


def _real_error_mm(cell, truth, plan, log):
    """The roller's position error on the mandrel [mm] per logged cycle, from the real arm and platform."""
    n = log.length
    assert n == plan.n
    robot = truth.robot if truth.robot is not None else cell.robot
    q = cell.robot.dh_from_controller(log.J[:n])
    T_w_roller = cell.T_world_robot @ robot.fk(q) @ cell.T_flange_roller
    T_m_roller = inv_T(cell.T_world_mandrel(log.pose[:n], log.phi[:n])) @ T_w_roller
    err = np.linalg.norm(T_m_roller[:, :3, 3] - plan.T_mandrel_roller[:n, :3, 3], axis=1) * 1e3
    assert np.allclose(err, np.linalg.norm(log.rel_err[:n, :3], axis=1) * 1e3, atol=1e-9)
    return err, q, T_w_roller


def _run(cell, plan, truth, **options):
    opt = SimOptions(settle_s=SETTLE_S, **options)
    r = simulate(cell, plan, QpOffsets(), seed=0, truth=truth, options=opt)
    assert r.metrics.completed, r.fault
    return r


@pytest.mark.slow
@pytest.mark.parametrize("spec", [JOINT_LIMIT, WRIST_DIP], ids=lambda s: s.name)
def test_the_qp_meets_the_noise_floor_on_the_thesis_courses_at_80_mm_s(spec):
    cell = Cell.default()
    plan = course_plan(dataclasses.replace(spec, speed=80e-3), cell)
    truth = Truth.uncalibrated(cell)
    assert truth.serial_feedforward < 1.0
    r = _run(cell, plan, truth)
    err, q, T_w_roller = _real_error_mm(cell, truth, plan, r.log)
    assert float(np.percentile(err, 95)) <= BOUND_MM
    # the world is not the model: the nominal arm puts the roller elsewhere (the error the loop removed)
    T_nominal = cell.T_world_robot @ cell.robot.fk(q) @ cell.T_flange_roller
    assert float(np.median(np.linalg.norm(T_nominal[:, :3, 3] - T_w_roller[:, :3, 3], axis=1))) > 0.3e-3


@pytest.mark.slow
def test_the_qp_completes_the_demo_course_planned_at_its_margins(demo):
    from planner.timing import time_parameterize

    cell, decs = demo
    plan = time_parameterize(decs[1], cell, layup_speed=50e-3)
    J = cell.robot.controller_from_dh(plan.q)
    lim = cell.robot.limits
    # the case: J5 within 0.5 deg of its limit somewhere on the plan (the NLP keeps 0.2 deg)
    assert float(np.minimum(J[:, 4] - lim.lower[4], lim.upper[4] - J[:, 4]).min()) < np.radians(0.5)
    truth = Truth.uncalibrated(cell)
    r = _run(cell, plan, truth)
    err, _, _ = _real_error_mm(cell, truth, plan, r.log)
    assert float(np.percentile(err, 95)) <= BOUND_MM
    # the serial target was never held (the QP's joint rows predict what the supervisor checks)
    holds = r.corrector.holds
    assert all(holds[c] == 0 for c in ("joint_limit", "joint_rate", "wrist", "serial_unreachable")), holds


@pytest.mark.slow
def test_the_qp_is_not_thrown_by_a_lagging_serial_servo(demo):
    """Feed-forward gain 0.9 (calibrated world, the demo's third course, 80 mm/s): the serial tool bias learns
    the lag; a QP that linearised at the lagging encoders counted it twice (p95 2.5 mm before the fix)."""
    from planner.timing import time_parameterize

    cell, decs = demo
    plan = time_parameterize(decs[2], cell, layup_speed=80e-3)
    truth = Truth.calibrated()
    r = _run(cell, plan, truth, serial_feedforward=0.9)
    err, _, _ = _real_error_mm(cell, truth, plan, r.log)
    assert float(np.percentile(err, 95)) <= BOUND_MM
