"""experiments.bowl_radius on the fitted Denso cell (reduced scans) and the chapter-3 y-up mapping."""

import math

import numpy as np
import pytest

from experiments.bowl_radius import (THESIS_OFFSET, Setup, bowl_courses, feasible, feasible_detail, radius_scan,
                                     violations)
from kinematics import Cell
from kinematics.transforms import (CH3_TO_ZUP, T_from_pose, chapter3_offset_pose, from_chapter3, rot_x,
                                   to_chapter3)
from planner.decompose import rule_based
from planner.decompose.result import Decomposition
from planner.mandrels import Bowl

CELL = Cell.denso_bowl()


def test_bowl_courses_lie_on_the_bowl_with_roller_frames():
    bowl = Bowl(radius=0.06)
    courses = bowl_courses(bowl)
    assert any(c.name.startswith("hoop") for c in courses) and any(c.name.startswith("rim") for c in courses)
    for c in courses:
        T = c.T_mandrel_roller
        assert bowl.distance(T[:, :3, 3]).max() < 1e-9
        np.testing.assert_allclose(-T[:, :3, 2], bowl.normal(T[:, :3, 3]), atol=1e-9)  # z into the surface
        R = T[:, :3, :3]
        np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    # rim lines are centred: their positions are symmetric about the axis, one course width apart
    xs = np.unique(np.round([c.T_mandrel_roller[0, 0, 3] for c in courses if c.name.startswith("rim")], 9))
    np.testing.assert_allclose(np.sort(-xs), xs, atol=1e-9)
    np.testing.assert_allclose(np.diff(xs), 8 * 3.175e-3, atol=1e-9)


def test_the_tests_bowl_hoops_and_nlp_options_are_the_experiments():
    from helpers import BOWL_COURSE_WIDTH, BOWL_NLP_OPTIONS, bowl_hoop

    from experiments.bowl_radius import COURSE_WIDTH, NLP_OPTIONS

    assert BOWL_NLP_OPTIONS == NLP_OPTIONS and BOWL_COURSE_WIDTH == COURSE_WIDTH
    for radius in (0.05, 0.065):
        bowl = Bowl(radius=radius)
        hoops = [c for c in bowl_courses(bowl) if c.name.startswith("hoop")]
        assert len(hoops) > 1
        for k, h in enumerate(hoops):
            mine = bowl_hoop(bowl, k)
            assert mine.name == h.name
            np.testing.assert_allclose(mine.s, h.s, atol=1e-15)
            np.testing.assert_allclose(mine.T_mandrel_roller, h.T_mandrel_roller, atol=1e-15)


def test_the_chapter3_mapping_round_trips_and_is_a_rotation():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(20, 3))
    np.testing.assert_allclose(to_chapter3(from_chapter3(v)), v, atol=1e-15)
    np.testing.assert_allclose(from_chapter3(to_chapter3(v)), v, atol=1e-15)
    assert np.linalg.det(CH3_TO_ZUP) == pytest.approx(1.0)
    # chapter 3's y (up) is z; its x-z plane (the rim's plane, Eq. 3-1's hexagons at y = 0) is horizontal
    np.testing.assert_allclose(from_chapter3([0.0, 1.0, 0.0]), [0.0, 0.0, 1.0])
    assert from_chapter3([1.0, 0.0, 0.0])[2] == 0.0 and from_chapter3([0.0, 0.0, 1.0])[2] == 0.0
    # a rotation about a chapter-3 axis is the rotation about the mapped axis (R' = M R M^T)
    ax = rng.normal(size=3)
    ax /= np.linalg.norm(ax)
    p = chapter3_offset_pose([0.01, 0.02, 0.03], ax, 0.3)
    from kinematics.transforms import so3_exp
    R3 = so3_exp(ax * 0.3)
    np.testing.assert_allclose(T_from_pose(p)[:3, :3], CH3_TO_ZUP @ R3 @ CH3_TO_ZUP.T, atol=1e-12)
    np.testing.assert_allclose(p[:3], CH3_TO_ZUP @ [0.01, 0.02, 0.03], atol=1e-15)


def test_the_thesis_offset_is_a_13_mm_lift_8_mm_sideways_and_4_deg_about_x():
    np.testing.assert_allclose(THESIS_OFFSET[:3], [0.0, -0.008, 0.013], atol=1e-15)
    np.testing.assert_allclose(T_from_pose(THESIS_OFFSET)[:3, :3], rot_x(math.radians(4.0)), atol=1e-15)
    # reachable inside the crank range from the fitted cell's stationary pose
    theta = CELL.platform.ik(CELL.pose_stationary + THESIS_OFFSET)
    assert np.all(np.abs(theta) <= 0.9948)


def test_the_fitted_cell_gives_the_thesis_62_mm_with_reach_binding_at_a_rim_line():
    sc = radius_scan(CELL, "stationary", 0.060, 0.064, 1e-3, give_up=2)
    assert sc["best"] == pytest.approx(0.062) and sc["no_hole"] == pytest.approx(0.062) and not sc["holes"]
    b = sc["binding"]
    assert b["radius_mm"] == 63.0 and b["kind"] == "reach" and b["course"].startswith("rim")


def test_the_fitted_cell_gives_the_thesis_75_mm_with_the_offset():
    sc = radius_scan(CELL, "thesis_offset", 0.074, 0.077, 1e-3, give_up=2)
    assert sc["best"] == pytest.approx(0.075) and not sc["holes"]
    assert sc["binding"]["radius_mm"] == 76.0 and sc["binding"]["kind"] == "reach"


@pytest.mark.slow
def test_the_nlp_lays_beyond_the_offsets_75_mm_and_passes_the_strict_recheck():
    ok, v, extra = feasible_detail(CELL, 0.077, "nlp")
    assert ok and v is None and extra["nlp_courses"] > 0 and extra["strict_violations"] == 0
    assert not feasible(CELL, 0.077, "thesis_offset")


def test_strict_criterion_names_joint_and_the_denso_wrist_only_while_the_arm_moves():
    task = bowl_courses(Bowl(radius=0.05))[0]                     # hoop0: the robot stands still
    d = rule_based(task, CELL, platform_pose=CELL.pose_stationary, spindle="follow")
    assert np.abs(np.diff(d.q, axis=0)).max() < 1e-9
    J = CELL.robot.controller_from_dh(d.q)

    def with_q(q):
        return Decomposition(task=task, q=q, pose=d.pose, phi=d.phi, theta=d.theta, method="rule")
    # J5 put at 0.5 deg on every waypoint while standing still: the Denso's wrist is not a violation
    J0 = J.copy()
    J0[:, 4] = math.radians(0.5)
    still = with_q(CELL.robot.dh_from_controller(J0))
    assert not [x for x in violations(still, CELL, "strict") if x.kind == "wrist"]
    # the same J5 while the arm moves (J1 sweeps): a wrist violation on every waypoint, by 0.5 deg
    J1 = J0.copy()
    J1[:, 0] += np.linspace(0.0, 0.1, task.n)
    moving = [x for x in violations(with_q(CELL.robot.dh_from_controller(J1)), CELL, "strict") if x.kind == "wrist"]
    assert len(moving) == task.n and moving[0].amount == pytest.approx(math.radians(0.5))
    # J2 past its upper limit by 0.1 rad: named as joint J2 with that amount, and not at all under "thesis"
    J2 = J.copy()
    J2[:, 1] = CELL.robot.limits.upper[1] + 0.1
    over = with_q(CELL.robot.dh_from_controller(J2))
    j = [x for x in violations(over, CELL, "strict") if x.kind == "joint"]
    assert {x.joint for x in j} == {"J2"} and j[0].amount == pytest.approx(0.1)
    assert not [x for x in violations(over, CELL, "thesis") if x.kind == "joint"]
    with pytest.raises(ValueError, match="criterion"):
        violations(d, CELL, "lenient")


def test_contact_azimuth_moves_the_contact_point_round_the_hoop():
    task = bowl_courses(Bowl(radius=0.05))[0]
    a = rule_based(task, CELL, spindle="follow")
    b = rule_based(task, CELL, spindle="follow", contact_azimuth=math.radians(15.0))
    # the spindle profile turns by the azimuth and the roller in the world moves 15 deg round the axis
    np.testing.assert_allclose(b.phi - a.phi, math.radians(15.0), atol=1e-12)
    pa = (CELL.T_world_robot @ CELL.robot.fk(a.q[0]))[:3, 3] - CELL.T_world_mandrel(a.pose[0], a.phi[0])[:3, 3]
    pb = (CELL.T_world_robot @ CELL.robot.fk(b.q[0]))[:3, 3] - CELL.T_world_mandrel(b.pose[0], b.phi[0])[:3, 3]
    ang = (math.degrees(math.atan2(pb[1], pb[0]) - math.atan2(pa[1], pa[0])) + 180.0) % 360.0 - 180.0
    assert ang == pytest.approx(15.0, abs=1e-6)


@pytest.mark.slow
def test_the_experiment_json_on_a_reduced_scan(tmp_path):
    import json

    from experiments.bowl_radius import run
    res = run(tmp_path, figures=False, start=0.061, stop=0.064, step=1e-3)
    assert res["stationary_mm"] == 62.0 and res["stationary_no_hole_mm"] == 62.0
    assert res["binding"]["stationary"]["radius_mm"] == 63.0 and res["binding"]["stationary"]["kind"] == "reach"
    assert res["thesis_offset_mm"] == 64.0 and res["nlp_mm"] == 64.0      # the scan's upper end
    assert res["nlp_strict_violations"] == 0 and res["nlp_global_starts"] >= 1
    assert res["layout"]["world_platform"] == [321.3, 0.0, 129.4, -90.0, 0.0, 0.0]
    assert "strict_criterion" in res and res["criterion"] == "thesis"
    assert json.loads((tmp_path / "results.json").read_text()) == json.loads(json.dumps(res))
    assert "| platform still (rule-based) | 62.0 | 62.0 | 62 |" in (tmp_path / "table.md").read_text()
