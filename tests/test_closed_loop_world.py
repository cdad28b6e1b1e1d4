"""The issue's last must-show on a reduced grid: with the uncalibrated truth (Tables 5-1/5-2 platform and a
perturbed serial arm) the QP completes the course at each speed with the relative pose error's p95 within 3x
the sensor's noise floor, the error recomputed here from the log's real poses (not from ``rel_err``)."""

import dataclasses

import numpy as np
import pytest

from experiments.closed_loop import NOISE_FLOOR_MM, SETTLE_S
from kinematics.cell import Cell
from kinematics.transforms import inv_T
from planner.online import QpOffsets
from planner.scenarios import WRIST_DIP, course_plan
from planner.simulate import SimOptions, Truth, simulate


@pytest.mark.slow
@pytest.mark.parametrize("speed_mm_s", [30, 50])
def test_the_qp_meets_the_noise_floor_in_the_uncalibrated_world(speed_mm_s):
    cell = Cell.default()
    plan = course_plan(dataclasses.replace(WRIST_DIP, speed=speed_mm_s * 1e-3), cell)
    truth = Truth.uncalibrated(cell)
    r = simulate(cell, plan, QpOffsets(), seed=0, truth=truth, options=SimOptions(settle_s=SETTLE_S))
    assert r.metrics.completed, r.fault
    L = r.log
    n = L.length
    assert n == plan.n
    # the real roller (the truth arm's FK of the joints) on the real mandrel (the logged real platform pose)
    q = cell.robot.dh_from_controller(L.J[:n])
    T_w_roller = cell.T_world_robot @ truth.robot.fk(q) @ cell.T_flange_roller
    T_m_roller = inv_T(cell.T_world_mandrel(L.pose[:n], L.phi[:n])) @ T_w_roller
    err_mm = np.linalg.norm(T_m_roller[:, :3, 3] - plan.T_mandrel_roller[:n, :3, 3], axis=1) * 1e3
    assert np.allclose(err_mm, np.linalg.norm(L.rel_err[:n, :3], axis=1) * 1e3, atol=1e-9)
    assert float(np.percentile(err_mm, 95)) <= 3.0 * NOISE_FLOOR_MM
    # the world is not the model: the nominal arm puts the roller elsewhere (the error the loop removed)
    T_nominal = cell.T_world_robot @ cell.robot.fk(q) @ cell.T_flange_roller
    assert float(np.median(np.linalg.norm(T_nominal[:, :3, 3] - T_w_roller[:, :3, 3], axis=1))) > 0.3e-3
