"""experiments.joint_limit / wrist_singularity / wrist_crossing (quick mode: the critical part of each
course, same policies, same noise, latency and seed): the thesis's outcomes and the QP's."""

import json
from pathlib import Path

import pytest

from experiments import joint_limit, wrist_crossing, wrist_singularity

KEYS = {"completed", "stop_time_s", "max_abs_j5_deg", "min_abs_j5_deg", "max_rel_pos_err_mm",
        "max_rel_rot_err_deg", "rms_sync_err_mm", "max_platform_offset_mm", "max_platform_offset_deg"}


def test_test_one_joint_limit(tmp_path):
    res = joint_limit.run(out_dir=tmp_path, seed=0, quick=True)
    none, rule, qp = res["none"], res["rule"], res["qp"]
    assert not none["completed"] and none["fault"] == "joint_limit"
    # the safety supervisor stops it before the limit (nothing beyond 120 - 0.02 deg is commanded; the servo
    # lags its command)
    assert 119.9 <= none["max_abs_j5_deg"] <= 120.0 - 0.02 + 1e-9
    assert rule["completed"] and rule["max_abs_j5_deg"] < 120.0
    assert qp["completed"] and qp["max_abs_j5_deg"] < 120.0
    # completing means on the path: the roller stays within a tow's tolerance of its pose on the mandrel
    # (a controller clipping the corrections once left the rule 12-17 mm off and still "completed")
    assert rule["max_rel_pos_err_mm"] < 1.5 and qp["max_rel_pos_err_mm"] < 0.5
    assert qp["max_rel_pos_err_mm"] < rule["max_rel_pos_err_mm"]
    assert qp["rms_sync_err_mm"] < rule["rms_sync_err_mm"]
    assert (tmp_path / "table.md").exists() and (tmp_path / "results.json").exists()


def test_test_two_wrist_singularity(tmp_path):
    res = wrist_singularity.run(out_dir=tmp_path, seed=0, quick=True)
    none, rule, qp = res["none"], res["rule"], res["qp"]
    assert not none["completed"] and none["fault"] == "wrist_singularity"
    # stopped by the supervisor at its wrist margin (3.6 deg), before the Fanuc's 3.5 deg zone
    assert 3.5 < none["min_abs_j5_deg"] <= 3.7
    assert rule["completed"] and rule["min_abs_j5_deg"] > 3.5
    assert qp["completed"] and qp["min_abs_j5_deg"] > 3.5
    assert rule["max_rel_pos_err_mm"] < 1.5 and qp["max_rel_pos_err_mm"] < 0.5      # on the path
    assert qp["max_rel_pos_err_mm"] < rule["max_rel_pos_err_mm"]
    assert qp["rms_sync_err_mm"] < rule["rms_sync_err_mm"]


def test_wrist_crossing_and_the_json_line(tmp_path, capsys):
    wrist_crossing.main(["--json", "--quick", "--out", str(tmp_path)])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(res) == {"none", "rule", "qp"}
    for rec in res.values():
        assert KEYS <= set(rec)
    assert not res["none"]["completed"]
    # the thesis's rule only shifts J5: it cannot pass a crossing without entering the zone
    assert not res["rule"]["completed"] and res["rule"]["min_abs_j5_deg"] <= 3.7     # the supervisor's stop
    assert res["qp"]["completed"] and res["qp"]["min_abs_j5_deg"] >= 3.5
    assert res["qp"]["max_rel_pos_err_mm"] < 0.5                                     # around it on the path
    assert "cannot" in (tmp_path / "table.md").read_text() or "only shifts" in (tmp_path / "table.md").read_text()


CASE_KEYS = {"course", "policy", "truth", "speed_mm_s", "completed", "rel_err_p95_mm", "rel_err_max_mm",
             "supervisor_holds"}


@pytest.mark.slow
def test_closed_loop_reduced_grid_and_its_json_line(tmp_path, capsys):
    """The reduced grid (the demo's last course and Test Two at 50 mm/s, none / QP, the uncalibrated platform):
    the --json schema; the QP completes every course the planner made feasible (and Test Two, where the
    uncorrected robot is stopped by the supervisor at the wrist); the QP beats no correction at the median."""
    from experiments import closed_loop

    closed_loop.main(["--json", "--quick", "--out", str(tmp_path)])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    cases = res["cases"]
    assert cases and all(set(c) == CASE_KEYS for c in cases)
    full = json.loads((tmp_path / "results.json").read_text())["cases"]
    by = {(c["course"], c["policy"]): c for c in full}
    for (course, pol), c in by.items():
        if pol == "qp" and c["plan_feasible"] is not False:
            assert c["completed"], course
            assert c["supervisor_holds"] == 0, course
    dip_none = by[("wrist_singularity", "none")]
    assert not dip_none["completed"] and dip_none["stop"]["source"] == "supervisor"
    for course in {c["course"] for c in full}:
        assert by[(course, "qp")]["rel_err_median_mm"] < 0.2 * by[(course, "none")]["rel_err_median_mm"]


@pytest.mark.slow
def test_every_demo_course_under_the_qp_has_under_one_percent_fallback_cycles():
    """The demo job's NLP plans (the pipeline, examples/jobs/demo.toml) under the QP, calibrated platform: an
    NLP plan is a feasible start for the online QP (one safe set), fallback cycles < 1 % on every course."""
    from planner.jobs import load_job
    from planner.online import QpOffsets
    from planner.pipeline import plan_job
    from planner.simulate import simulate

    job = load_job(Path(__file__).resolve().parents[1] / "examples/jobs/demo.toml")
    pj = plan_job(job)
    cell, planned = pj.cell, pj.courses
    assert planned
    checked = 0
    for pc in planned:
        if not pc.plan.feasible:
            continue                        # a stricter time law may reject a course at the 8 ms level
        checked += 1
        r = simulate(cell, pc.plan, QpOffsets(), seed=0)
        c = r.corrector.counts
        assert r.metrics.completed, pc.name
        assert c["FALLBACK"] < 0.01 * sum(c.values()), (pc.name, c)
    if not checked:
        pytest.skip("no demo course was planned feasible")
