"""The NLP's declared constraint blocks: the per-waypoint rows, their names, bounds and margins, checked
against the numeric model (not the CasADi twin); the typed solve statistics and their JSON view."""

import dataclasses
import json

import casadi as ca
import numpy as np
import pytest

from kinematics import Cell
from planner.decompose import NlpOptions, SolveStats, TaskTrajectory, WaypointModel, optimal
from planner.decompose.nlp import BLOCKS, CONSTRAINT_NAMES, ConstraintBlock, margins_from_rows, row_bounds

CELL = Cell.default()


def configurations(n=5, seed=0):
    """``(n, 13)`` cell joints near the plan's usual region: controller joints, home pose + small offsets."""
    rng = np.random.default_rng(seed)
    J = np.deg2rad(np.array([0.0, 25.0, -25.0, 10.0, 30.0, 20.0]) + rng.uniform(-10, 10, (n, 6)))
    q = CELL.robot.dh_from_controller(J)
    pose = CELL.pose_home + rng.uniform(-1, 1, (n, 6)) * np.r_[0.01, 0.01, 0.01, 0.03, 0.03, 0.03]
    phi = rng.uniform(-1, 1, n)
    return np.column_stack([q, pose, phi])


def task_at(X):
    """The task the cell traces at ``X`` (numeric FK), so the pose rows vanish there."""
    T = CELL.roller_in_mandrel(X[:, :6], X[:, 6:12], X[:, 12])
    return TaskTrajectory(s=np.arange(len(X)) * 1e-3, T_mandrel_roller=T)


def test_the_rows_are_the_numeric_models_quantities():
    X = configurations()
    model = WaypointModel.of(CELL)
    assert model is WaypointModel.of(CELL)                       # compiled once per cell
    assert model.names == CONSTRAINT_NAMES == [r for b in BLOCKS for r in b.rows] and model.m == 27
    G = model.rows(task_at(X), X, (1.0, 1.0, 1.0))
    sl = model.slices
    np.testing.assert_allclose(G[:, sl["pose"]], 0.0, atol=1e-9)
    np.testing.assert_allclose(G[:, sl["joints"]], CELL.robot.controller_from_dh(X[:, :6]), atol=1e-12)
    np.testing.assert_allclose(G[:, sl["cranks"]], CELL.platform.ik(X[:, 6:12]), atol=1e-9)
    from constraints.platform_singularity import tangency_margins
    from constraints.singularity import singularity_factors

    tang = np.array([tangency_margins(CELL.platform, p, 0.0).value for p in X[:, 6:12]])
    np.testing.assert_allclose(G[:, sl["tangency"]], tang, atol=1e-9)
    f = singularity_factors(CELL.robot, X[:, :6])
    # the wrist row is θ5' (unfolded; |J5| on the M-20iA), elbow and shoulder the factors
    np.testing.assert_allclose(np.abs(G[:, sl["singularity"]][:, 0]),
                               np.abs(CELL.robot.controller_from_dh(X[:, :6])[:, 4]), atol=1e-12)
    np.testing.assert_allclose(G[:, sl["singularity"]][:, 1:], np.column_stack([f.elbow, f.shoulder]), atol=1e-12)
    G2 = model.rows(task_at(X), X, (-1.0, 1.0, -1.0))            # a side flips its row's sign
    np.testing.assert_allclose(G2[:, 24], -G[:, 24])
    np.testing.assert_allclose(G2[:, 26], -G[:, 26])


def test_bounds_and_margins_follow_the_blocks():
    X = configurations()
    o = NlpOptions()
    lo, hi = (b.reshape(len(X), -1) for b in row_bounds(CELL, o, len(X)))
    lim = CELL.robot.limits
    assert np.all(lo[:, :6] == 0) and np.all(hi[:, :6] == 0)
    np.testing.assert_array_equal(lo[0, 6:12], lim.lower + o.joint_margin)
    np.testing.assert_array_equal(hi[0, 12:18], CELL.platform.params.theta_limit - o.crank_margin)
    np.testing.assert_array_equal(lo[0, 24:], [o.wrist_margin, o.elbow_margin, o.shoulder_margin])
    from planner.decompose.nlp import singularity_sides

    G = WaypointModel.of(CELL).rows(task_at(X), X, singularity_sides(CELL, X[:, :6]))
    m = margins_from_rows(G, lo, hi, o)
    J = CELL.robot.controller_from_dh(X[:, :6])
    np.testing.assert_allclose(m["joint_limit"], np.minimum(J - lim.lower, lim.upper - J).min(axis=1), atol=1e-12)
    theta = CELL.platform.ik(X[:, 6:12])
    np.testing.assert_allclose(m["crank"], CELL.platform.params.theta_limit - np.abs(theta).max(axis=1), atol=1e-9)
    from constraints.safe_set import WRIST_STOP
    np.testing.assert_allclose(m["wrist"], np.abs(J[:, 4]) - WRIST_STOP, atol=1e-12)
    assert list(m) == ["joint_limit", "crank", "tangency", "wrist", "elbow", "shoulder"]


def test_a_scaled_block_enters_scaled_and_is_reported_unscaled():
    X = configurations(3)
    scaled = tuple(dataclasses.replace(b, scale=10.0) if b.name == "joints" else b for b in BLOCKS)
    model, plain = WaypointModel(CELL, scaled), WaypointModel.of(CELL)
    task = task_at(X)
    np.testing.assert_allclose(model.rows(task, X, (1.0, 1.0, 1.0)), plain.rows(task, X, (1.0, 1.0, 1.0)),
                               rtol=1e-14, atol=1e-14)
    raw = np.array(model.function(X[0], task_parameters_of(task)[:, 0], ca.DM([1.0, 1.0, 1.0]))).ravel()
    np.testing.assert_allclose(raw[6:12], 10.0 * CELL.robot.controller_from_dh(X[0, :6]), atol=1e-12)
    lo, _ = model.bounds(NlpOptions(), 1)
    np.testing.assert_allclose(lo[6:12], 10.0 * (CELL.robot.limits.lower + NlpOptions().joint_margin))


def task_parameters_of(task):
    from planner.decompose.nlp import task_parameters
    return task_parameters(task)


def test_a_block_whose_expression_does_not_match_its_rows_is_refused():
    bad = BLOCKS[:1] + (ConstraintBlock("joints", ("J1", "J2"), BLOCKS[1].expression, BLOCKS[1].bounds),)
    with pytest.raises(ValueError, match="'joints': expression has 6 rows, declared 2"):
        WaypointModel(CELL, bad)


def test_solve_stats_are_typed_and_their_json_is_the_plan_meta_view():
    from test_decompose import helix_task

    from planner.timing import time_parameterize

    task = helix_task(n=60)
    d = optimal(task, CELL, NlpOptions(grid_step=None))
    st = d.stats
    assert isinstance(st, SolveStats) and st.success and st.grid.every_waypoint and st.start.won == "warm_start"
    assert st.size.n_variables == 13 * task.n and st.size.n_waypoints == task.n
    assert st.residuals.max_pos_err_m < 1e-6 and st.clearance.rounds == 0
    j = json.loads(json.dumps(st.to_json()))
    assert j["iterations"] == st.iterations and j["grid"]["nodes"] == task.n and j["start"]["searched"] is False
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.objective = 0.0
    plan = time_parameterize(d, CELL, layup_speed=0.05)
    assert plan.meta["decomposition"] == {k: v for k, v in j.items() if not isinstance(v, (dict, list))}
