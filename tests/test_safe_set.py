"""The one safe set: its numbers come from the cell's data file (and are the thesis's where it gives them),
every layer reads them, and IssueKind.blocking is the one feasibility rule."""

import json
import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from constraints import safe_set as S
from kinematics import Cell, InvalidInputError
from kinematics.params import safe_set_data

CELL = Cell.default()


def raw_table():
    """The [default.safe_set] table, read here with tomllib (not the loader under test)."""
    text = resources.files("kinematics").joinpath("data", "cells.toml").read_text()
    return tomllib.loads(text)["default"]["safe_set"]


def test_the_thresholds_are_the_thesis_numbers_read_from_the_data_file():
    raw = raw_table()
    # thesis §7.3.1 / §7.3.2
    assert (raw["wrist_stop_deg"], raw["wrist_trigger_deg"], raw["limit_trigger_deg"]) == (3.5, 4.0, 0.2)
    assert S.WRIST_STOP == math.radians(raw["wrist_stop_deg"])
    assert S.WRIST_TRIGGER == math.radians(raw["wrist_trigger_deg"])
    assert S.LIMIT_TRIGGER == math.radians(raw["limit_trigger_deg"])
    pol, sup, plan = raw["policy"], raw["supervisor"], raw["plan"]
    assert S.POLICY.joint_margin == math.radians(pol["joint_margin_deg"])
    assert S.POLICY.elbow_margin == math.radians(pol["elbow_margin_deg"])
    assert S.POLICY.rate_fraction == pol["rate_fraction"]
    assert S.SUPERVISOR.wrist_margin == math.radians(sup["wrist_margin_deg"])
    assert S.SUPERVISOR.crank_margin == sup["crank_margin_rad"]
    assert (S.PLAN.crank_margin, S.PLAN.min_tangency, S.PLAN.elbow_margin, S.PLAN.shoulder_margin) == \
        (plan["crank_margin_rad"], plan["min_tangency"], plan["elbow_margin_m"], plan["shoulder_margin_m"])
    assert (S.PLAN.joint_margin, S.PLAN.wrist_margin) == (S.LIMIT_TRIGGER, S.WRIST_TRIGGER)
    S.check_nested()


def test_every_layer_reads_the_one_safe_set():
    from constraints.singularity import DEFAULT_WRIST_THRESHOLD
    from planner.decompose import NlpOptions, ThresholdOptions
    from planner.online import RuleOptions
    from planner.simulate.servo import WRIST_ZONE
    from planner.simulate.simulator import SimOptions

    t, r, o = ThresholdOptions(), RuleOptions(), NlpOptions()
    assert (t.wrist_stop, t.wrist_trigger, t.limit_trigger) == (S.WRIST_STOP, S.WRIST_TRIGGER, S.LIMIT_TRIGGER)
    assert (r.joint_threshold, r.wrist_threshold) == (S.LIMIT_TRIGGER, S.WRIST_TRIGGER)
    assert (o.joint_margin, o.wrist_margin, o.elbow_margin, o.shoulder_margin) == \
        (S.PLAN.joint_margin, S.PLAN.wrist_margin, S.PLAN.elbow_margin, S.PLAN.shoulder_margin)
    assert WRIST_ZONE == S.WRIST_STOP == SimOptions().wrist_zone
    assert DEFAULT_WRIST_THRESHOLD == S.WRIST_TRIGGER


def test_a_missing_or_bad_table_is_named(monkeypatch):
    with pytest.raises(InvalidInputError, match=r"\[denso_bowl.safe_set\]"):
        safe_set_data("denso_bowl")
    from kinematics import params

    cells = {"x": {"safe_set": {"plan": {"crank_margin_rad": "0.02"}}},
             "t": {"safe_set": {"a_deg": 90.0, "b_mm": 5.0, "c_m": 0.1, "d": 2.0}}}
    monkeypatch.setattr(params, "load_data", lambda name: cells)      # a cells.toml with these two tables
    with pytest.raises(InvalidInputError, match=r"cells.toml \[x.safe_set\].plan: 'crank_margin_rad' must be a number"):
        safe_set_data("x")
    assert safe_set_data("t") == {"a": math.pi / 2, "b": 0.005, "c": 0.1, "d": 2.0}


def controller_joints(j5_deg, j1_deg=0.0):
    J = np.deg2rad(np.array([[j1_deg, 25.0, -25.0, 10.0, j5_deg, 20.0]]))
    return CELL.robot.dh_from_controller(J)


@pytest.mark.parametrize("j1, j5, kind, blocking", [
    (None, 30.0, None, None),
    ("hi-0.1", 30.0, "near_limit", False),         # 0.1° inside J1's upper limit: within the 0.2° trigger
    ("hi+1", 30.0, "outside_limits", True),
    (None, 3.0, "wrist_zone", True),                # |J5| = 3° <= 3.5°
    (None, -3.6, None, None),                       # outside the stop (the 4° trigger is not an issue)
])
def test_joint_issues_and_the_blocking_rule(j1, j5, kind, blocking):
    from planner.decompose import Decomposition, IssueKind, TaskTrajectory

    hi = math.degrees(CELL.robot.limits.upper[0])
    j1_deg = 0.0 if j1 is None else hi - 0.1 if j1 == "hi-0.1" else hi + 1.0
    q = controller_joints(j5, j1_deg)
    theta = CELL.platform.ik(CELL.pose_home)[None]
    issues = S.joint_issues(q, theta, CELL)
    if kind is None:
        assert issues == []
        return
    assert [i.kind for i in issues] == [kind] and issues[0].index == 0
    assert isinstance(issues[0].kind, IssueKind) and issues[0].kind.blocking is blocking
    assert issues[0].value == pytest.approx(j1_deg if kind != "wrist_zone" else j5)
    T = CELL.roller_in_mandrel(q, CELL.pose_home, 0.0)
    task = TaskTrajectory(s=np.zeros(1), T_mandrel_roller=T, name="one")
    d = Decomposition(task=task, q=q, pose=CELL.pose_home[None], phi=np.zeros(1), theta=theta, method="rule",
                      issues=issues)
    assert d.feasible is (not blocking)
    assert json.loads(json.dumps([list(i) for i in issues]))[0][1] == kind   # the JSON keeps the string


def test_crank_range_and_out_of_reach_are_blocking():
    from planner.decompose import IssueKind

    theta = np.full((1, 6), CELL.platform.params.theta_limit + 1e-3)
    issues = S.joint_issues(controller_joints(30.0), theta, CELL)
    assert {i.kind for i in issues} == {IssueKind.CRANK_RANGE} and len(issues) == 6
    assert {i.joint for i in issues} == {f"crank{k}" for k in range(1, 7)}
    assert IssueKind("out_of_reach").blocking and not IssueKind.NEAR_LIMIT.blocking
    assert [k for k in IssueKind if not k.blocking] == [IssueKind.NEAR_LIMIT]
