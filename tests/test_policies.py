import json
import statistics
from types import SimpleNamespace

import numpy as np
import pytest

from experiments.policies import POLE_CLEARANCE, POLICIES, bowl_course, diagnose, main, run, summarise
from kinematics import Cell
from kinematics.errors import InvalidInputError
from planner.decompose import WaypointIssue

N_COURSES = 6  # quick courses; with seed 0 the bowl's 6th course crosses the wrist singularity


def _strip_times(rows):
    """Rows without the wall-clock fields (the only part of a run that may differ between two runs)."""
    out = []
    for r in rows:
        r = json.loads(json.dumps(r, default=str))
        for p in POLICIES:
            r[p].pop("solve_s", None)
        out.append(r)
    return out


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("policies")
    return out, run(out, seed=0, courses=N_COURSES, quick=True, figures=False)


def test_json_line_has_the_issue_keys_and_is_deterministic(quick, tmp_path, capsys):
    _, res = quick
    main(["--json", "--quick", "--seed", "0", "--courses", str(N_COURSES), "--out", str(tmp_path)])
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(line) == {"courses", "completed", "median_rel_pos_err_mm", "median_platform_excursion_mm"}
    for key in ("completed", "median_rel_pos_err_mm", "median_platform_excursion_mm"):
        assert set(line[key]) == set(POLICIES)
    # same seed, same arguments, a second process-level run: the same summary and the same rows
    assert line == res["summary"]
    again = json.loads((tmp_path / "results.json").read_text())
    assert _strip_times(again["rows"]) == _strip_times(res["rows"])


def test_files_written_match_the_returned_result(quick):
    out, res = quick
    saved = json.loads((out / "results.json").read_text())
    assert saved["summary"] == res["summary"] and saved["seed"] == 0 and saved["quick"] is True
    table = (out / "table.md").read_text()
    assert all(f"| {k} | {r['name']} |" in table for k, r in enumerate(res["rows"]))
    assert not (out / "policies.png").exists()  # figures=False


def test_courses_alternate_between_the_y_shape_and_the_bowl_with_distinct_draws(quick):
    _, res = quick
    rows = res["rows"]
    assert [r["course"]["mandrel"] for r in rows] == ["yshape", "bowl"] * (N_COURSES // 2)
    assert len({r["name"] + json.dumps(r["course"], sort_keys=True) for r in rows}) == N_COURSES


def test_summary_counts_and_medians_follow_from_the_rows(quick):
    _, res = quick
    rows, s = res["rows"], res["summary"]
    assert s["courses"] == len(rows) == N_COURSES
    for p in POLICIES:
        assert 0 <= s["completed"][p] <= s["courses"]
        assert s["completed"][p] == sum(r[p]["completed"] for r in rows)
        errs = [r[p]["max_rel_pos_err_mm"] for r in rows if r[p]["max_rel_pos_err_mm"] is not None]
        assert s["median_rel_pos_err_mm"][p] == pytest.approx(statistics.median(errs), abs=1e-4)
    for r in rows:  # a completed run has no fault, a failed one names it
        for p in POLICIES:
            assert (r[p]["fault"] is None) == r[p]["completed"]
    assert all(r["none"]["platform_excursion_mm"] == 0.0 for r in rows)  # nothing moves the platform


def test_rule_completes_every_course_none_completes(quick):
    # the rule-based policy acts only on triggers: without one it runs the plan as "none" does
    _, res = quick
    for r in res["rows"]:
        if r["none"]["completed"]:
            assert r["rule"]["completed"], r["name"]


def test_a_course_none_fails_has_a_diagnosed_rule_plan(quick):
    _, res = quick
    failed = [r for r in res["rows"] if not r["none"]["completed"]]
    assert failed  # seed 0 has one (the wrist crossing on the bowl): the diagnosis is exercised
    for r in failed:
        assert r["diagnosis"]["reason"] != "-" and r["diagnosis"]["first_issue"] is not None


def test_nlp_verdicts_are_consistent_with_the_simulated_runs(quick):
    # "the NLP reports feasible -> the run completes" is NOT asserted: it is false in general (seed 0,
    # full size, course 9: the waypoints keep |J5| >= 4 deg but the timed plan dips to 0.4 deg between
    # the first two waypoints and the simulated robot stops in the wrist zone).
    _, res = quick
    for r in res["rows"]:
        x = r["nlp"]
        assert (x["fault"] == "infeasible") == (not x["feasible"]), r["name"]
        if x["completed"]:  # a completed NLP run comes from a feasible plan that was timed and simulated
            assert x["feasible"] and x["max_rel_pos_err_mm"] is not None and x["timed_min_abs_j5_deg"] > 0
    assert any(r["nlp"]["completed"] for r in res["rows"])


def test_bowl_courses_end_before_the_pole():
    cut = 0
    for s in range(6):
        c, info = bowl_course(np.random.default_rng(s), 0.35, 0.005)
        r_axis = np.hypot(c.points[:, 0], c.points[:, 1])
        assert r_axis.min() >= POLE_CLEARANCE - 1e-12
        cut += info["cut_at_pole"]
        # the course is still a constant-angle course from its drawn start
        assert c.s[-1] <= 0.35 + 1e-9
    assert cut >= 1  # seeds 0..5 include courses that would spiral into the pole


def test_diagnose_names_joints_past_their_limits_and_a_wrist_crossing():
    cell = Cell.default()
    robot = cell.robot
    hi = np.rad2deg(robot.limits.upper)
    n = 5
    J = np.tile(np.deg2rad([0.0, 10.0, 20.0, 0.0, 30.0, 0.0]), (n, 1))
    J[3, 1] = np.deg2rad(hi[1] + 10.0)  # J2 10 deg past its upper limit
    J[:, 4] = np.deg2rad([30.0, 10.0, -2.0, -10.0, -30.0])  # J5 changes sign
    rule = SimpleNamespace(q=robot.dh_from_controller(J), task=SimpleNamespace(n=n),
                           issues=[WaypointIssue(2, "wrist_zone", "J5", -2.0), WaypointIssue(3, "outside_limits",
                                                                                          "J2", hi[1] + 10.0)])
    d = diagnose(rule, cell)
    assert d["beyond_deg"] == {"J2": pytest.approx(10.0, abs=1e-6)}
    assert d["wrist_crossing"] and d["min_abs_j5_deg"] == pytest.approx(2.0, abs=1e-9)
    assert d["first_issue"] == pytest.approx(2 / (n - 1))
    assert "J2 10.0 deg past its limit (> 4 deg offset)" in d["reason"] and "wrist crossing" in d["reason"]
    clean = SimpleNamespace(q=robot.dh_from_controller(np.tile(J[0], (n, 1))), task=rule.task, issues=[])
    assert diagnose(clean, cell) == {"beyond_deg": {}, "wrist_crossing": False, "min_abs_j5_deg": 30.0,
                                     "out_of_reach": 0, "first_issue": None, "reason": "-"}


def test_summarise_empty_rows_and_bad_course_count():
    s = summarise([])
    assert s["courses"] == 0 and all(v is None for v in s["median_rel_pos_err_mm"].values())
    for bad in (0, -3, 2.5, True):
        with pytest.raises(InvalidInputError, match="courses"):
            run("/nonexistent-never-written", courses=bad)

