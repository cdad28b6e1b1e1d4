"""The pipeline split by concern: a job's cell and mandrel are built once per job (planning and writing),
`plan_job` returns a typed `PlannedJob`, the statuses are `StrEnum`s whose JSON is their value, and the
mandrel's solid (`Mandrel.to_solid`) is placed by the job's placement."""

import json
from pathlib import Path

import numpy as np
import pytest

from planner.jobs import parse_job

# a Y-shape course planned by the rule (fast), written with every export and the report: before the split the
# writers rebuilt the mandrel for the URDF's mesh and for the report, and the cell once more
JOB = """name = "count"
[mandrel]
kind = "yshape"
radius = 50
placement = [0, 0, 15, 0, 0, 30]
[[plies]]
angle = 0
branches = ["A", "B"]
courses = 1
step = 5
[decomposition]
method = "rule"
[timing]
layup_speed = 80
[outputs]
formats = ["csv", "json", "urdf"]
report = true
figures = true
"""


def _counting(monkeypatch, owner, name, counts, key):
    real = getattr(owner, name)

    def counted(*args, **kwargs):
        counts[key] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(owner, name, counted)


def test_a_job_builds_its_cell_and_mandrel_once(tmp_path, monkeypatch):
    from planner import mandrels
    from planner.jobs import build, load
    from planner.pipeline import run_job

    job = parse_job(JOB)
    counts = {"build_mandrel": 0, "mandrel_from_dict": 0, "cell": 0}
    _counting(monkeypatch, build, "build_mandrel", counts, "build_mandrel")
    _counting(monkeypatch, mandrels, "mandrel_from_dict", counts, "mandrel_from_dict")   # any other path too
    _counting(monkeypatch, load, "build_cell", counts, "cell")                   # what Job.build_cell runs
    run = run_job(job, tmp_path / "out")
    assert run.ok and run.report is not None
    out = tmp_path / "out"
    assert (out / "exports" / "mandrel.stl").is_file() and (out / "report.html").is_file()
    assert counts == {"build_mandrel": 1, "mandrel_from_dict": 1, "cell": 1}


def test_plan_job_returns_what_the_writers_need(tmp_path):
    from planner.jobs.build import placement_T
    from planner.mandrels import YShape
    from planner.outputs import write_outputs
    from planner.pipeline import CourseStatus, PlannedJob, plan_job

    job = parse_job(JOB)
    pj = plan_job(job)
    assert isinstance(pj, PlannedJob) and isinstance(pj.mandrel, YShape) and pj.clearance is None
    assert pj.cell.name == job.build_cell().name
    assert np.allclose(pj.T_mandrel_geometry, placement_T(job))
    assert [r.name for r in pj.results] == [c.name for c in pj.courses] == ["ply0_c00"]
    assert pj.status is CourseStatus.OK and pj.results[0].status is CourseStatus.OK
    pc = pj.courses[0]
    assert pc.plan.meta["course"] == "ply0_c00" and pc.plan.meta["job"] == "count"
    # the decomposition's typed stats are written as their JSON view (a dict of the rule's keys), not a repr
    assert pc.plan.meta["decomposition_stats"] == json.loads(json.dumps(pc.decomposition.stats.to_json()))
    report, exports, withheld = write_outputs(pj, tmp_path)
    assert report is not None and withheld == {}
    assert exports["json"] == ["exports/ply0_c00.plan.json"]
    assert (tmp_path / "plans" / "ply0_c00.npz").is_file()


def test_statuses_are_str_enums_whose_json_is_their_value():
    from planner.batch import STATUSES, BatchResult, JobOutcome, JobStatus
    from planner.pipeline import CourseResult, CourseStatus, JobRun

    r = CourseResult("ply0_c00", 0, 0, "infeasible")         # a plain string is taken and typed
    assert r.status is CourseStatus.INFEASIBLE and f"{r.status}" == str(r.status) == "infeasible"
    assert repr([r.status]) == "['infeasible']"                # printed containers read as before, too
    with pytest.raises(ValueError, match="'bogus' is not a valid CourseStatus"):
        CourseResult("ply0_c00", 0, 0, "bogus")
    run = JobRun("j", "h", Path("o"), [CourseResult("a", 0, 0, CourseStatus.OK), r], None)
    assert run.status is CourseStatus.INFEASIBLE and not run.ok
    text = json.dumps(run.to_dict())
    assert '"status": "infeasible"' in text and json.loads(text)["courses"][0]["status"] == "ok"
    assert JobRun("j", "h", Path("o"), [], None).status == "failed"   # no course: failed
    assert [s.value for s in STATUSES] == ["done", "skipped", "infeasible", "failed", "invalid",
                                           "interrupted"]
    o = JobOutcome("j", "j.toml", "done")
    assert o.status is JobStatus.DONE and repr({"j": o.status}) == "{'j': 'done'}"
    with pytest.raises(ValueError, match="is not a valid JobStatus"):
        JobOutcome("j", "j.toml", "finished")
    d = BatchResult([o, JobOutcome("k", "k.toml", JobStatus.INVALID)], Path("o"), 0.0).to_dict()
    assert json.loads(json.dumps(d))["counts"] == {"done": 1, "skipped": 0, "infeasible": 0, "failed": 0,
                                                   "invalid": 1, "interrupted": 0}
    assert all(type(k) is str for k in d["counts"])


def test_the_solid_is_placed_and_a_plane_has_none():
    from kinematics.transforms import T_from_pose
    from planner.mandrels import Cylinder, Mandrel, Plane

    m = Cylinder(radius=0.05, length=0.3)
    T = T_from_pose([0.01, -0.02, 0.03, 0.2, -0.1, 0.3])
    here, placed = m.to_solid(), m.to_solid(T)
    V = np.c_[here.vertices, np.ones(len(here.vertices))] @ T.T
    assert np.allclose(placed.vertices, V[:, :3], atol=1e-12) and placed.is_volume
    assert Plane().to_solid() is None and Mandrel.to_solid(Plane()) is None   # the override = the mesh's answer
