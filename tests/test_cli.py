"""The ``coafp`` command line: exit codes, error messages, JSON summaries, inspect/export, the experiment dispatcher."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from kinematics.cell import Cell
from planner.cli import app, demo_job_path, experiment_names, main
from planner.export.json import read_json
from planner.check import PlanCheck
from planner.plan import Plan

ROOT = Path(__file__).resolve().parents[1]
BROKEN = sorted((ROOT / "examples" / "jobs" / "broken").glob("*.toml"))
runner = CliRunner()
CELL = Cell.default()


def invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def expected_field(path: Path) -> str:
    return re.match(r"# expect: field=(.*?) ;", path.read_text().splitlines()[0]).group(1).strip()


@pytest.mark.parametrize("path", BROKEN, ids=[p.stem for p in BROKEN])
def test_malformed_job_exits_2_naming_the_problem(path, tmp_path):
    r = invoke("plan", path, "-o", tmp_path / "out", "--json")
    assert r.exit_code == 2
    assert str(path) in r.stderr
    field = expected_field(path)
    if field:
        assert field in r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["ok"] is False and summary["exit_code"] == 2
    assert not (tmp_path / "out").exists(), "nothing written for a bad job"


def test_module_entry_point_runs_and_exits_2_on_bad_input(tmp_path):
    r = subprocess.run([sys.executable, "-m", "planner.cli", "plan", str(BROKEN[0]), "-o", str(tmp_path)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "TOML syntax error" in r.stderr
    r = subprocess.run([sys.executable, "-m", "planner.cli", "--help"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0
    for cmd in ("plan", "batch", "simulate", "experiment", "export", "inspect", "demo"):
        assert cmd in r.stdout


def test_usage_errors_exit_2(tmp_path):
    assert invoke("plan").exit_code == 2                       # missing argument
    assert invoke("nosuchcommand").exit_code == 2
    assert invoke("simulate", tmp_path, "--policy", "magic").exit_code == 2
    assert main(["plan", str(BROKEN[0]), "-o", str(tmp_path)]) == 2
    assert main(["--help"]) == 0


def synthetic_plan(n=200) -> Plan:
    t = np.arange(n) * 0.008
    q = CELL.robot.dh_from_controller(np.deg2rad([5.0, 20.0, 10.0, 10.0, -60.0, 30.0])) + \
        np.outer(np.sin(t), np.deg2rad([5, 4, 3, 10, 8, 20]))
    pose = CELL.pose_home + np.outer(np.sin(t), [0.004, 0, 0.002, 0, 0.01, 0])
    phi = t.copy()
    T = CELL.roller_in_mandrel(q, pose, phi)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1))]
    return Plan(t=t, s=s, q=q, pose=pose, phi=phi, theta=CELL.platform.ik(pose), T_mandrel_roller=T,
                meta={"course": "ply0_c00", "method": "rule", "cell": {"name": "default"},
                      "issues": [{"index": 1, "kind": "near_limit", "joint": "J2", "value": 1.0}]},
                check=PlanCheck())   # declared checked: runnable exports are written only for these


def test_inspect_plan_file_and_folder(tmp_path):
    plan = synthetic_plan()
    plan.save(tmp_path / "job" / "plans" / "ply0_c00")
    for target in (tmp_path / "job", tmp_path / "job" / "plans" / "ply0_c00.npz"):
        r = invoke("inspect", target, "--json")
        assert r.exit_code == 0, r.stderr
        rows = json.loads(r.stdout.strip().splitlines()[-1])["plans"]
        assert len(rows) == 1
        row = rows[0]
        assert row["samples"] == plan.n and row["duration_s"] == pytest.approx(plan.duration)
        assert row["issues"] == 1
        J = np.rad2deg(CELL.robot.controller_from_dh(plan.q))
        m = np.minimum(J - np.rad2deg(CELL.robot.limits.lower), np.rad2deg(CELL.robot.limits.upper) - J)
        assert row["min_joint_limit_margin_deg"] == pytest.approx(m.min(), abs=1e-3)
        assert row["max_platform_offset_mm"] == pytest.approx(4.0, abs=0.01)


def test_inspect_and_export_bad_input_exit_2(tmp_path):
    assert invoke("inspect", tmp_path / "nothing").exit_code == 2
    bad = tmp_path / "x.npz"
    bad.write_text("not a plan")
    (tmp_path / "x.json").write_text("{}")
    r = invoke("inspect", bad)
    assert r.exit_code == 2 and "cannot read" in r.stderr
    assert invoke("export", tmp_path / "nothing", "--format", "csv").exit_code == 2
    assert invoke("export", tmp_path, "--format", "pdf").exit_code == 2


def test_export_command_writes_the_formats(tmp_path):
    plan = synthetic_plan()
    plan.save(tmp_path / "job" / "plans" / "ply0_c00")
    r = invoke("export", tmp_path / "job", "--format", "json", "--format", "fanuc-ls", "-f", "urdf", "-f", "csv",
               "-o", tmp_path / "ex", "--json")
    assert r.exit_code == 0, r.stderr
    written = json.loads(r.stdout.strip().splitlines()[-1])["written"]
    assert set(written) == {"json", "fanuc-ls", "urdf", "csv"}
    back = read_json(tmp_path / "ex" / "ply0_c00.plan.json")
    np.testing.assert_array_equal(back.q, plan.q)
    assert (tmp_path / "ex" / "ply0_c00.ls").read_text().startswith("/PROG  PLY0_C00")
    assert (tmp_path / "ex" / "cell.urdf").exists() and (tmp_path / "ex" / "ply0_c00_robot.csv").exists()


def test_experiment_dispatcher(tmp_path, monkeypatch):
    names = experiment_names()
    assert "calibration" in names
    r = invoke("experiment", "no_such_experiment")
    assert r.exit_code == 2 and "allowed:" in r.stderr and "calibration" in r.stderr

    # a stand-in experiment module: the dispatcher passes --json and the extra options through
    import experiments

    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "fake_exp.py").write_text(
        "import json, sys\n"
        "def main(argv=None):\n"
        "    print(json.dumps({'argv': argv}))\n"
        "    if '--fail' in argv: raise SystemExit(1)\n")
    monkeypatch.setattr(experiments, "__path__", list(experiments.__path__) + [str(pkg)])
    assert "fake_exp" in experiment_names()
    r = invoke("experiment", "fake_exp", "--json", "--seed", "3")
    assert r.exit_code == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {"argv": ["--json", "--seed", "3"]}
    assert invoke("experiment", "fake_exp", "--fail").exit_code == 1
    # a main() without parameters reads sys.argv
    (pkg / "fake_argv.py").write_text(
        "import json, sys\n"
        "def main():\n"
        "    print(json.dumps({'argv': sys.argv[1:]}))\n")
    r = invoke("experiment", "fake_argv", "--json", "--out", "x")
    assert r.exit_code == 0 and json.loads(r.stdout.strip().splitlines()[-1]) == {"argv": ["--json", "--out", "x"]}


def test_demo_job_is_found_and_the_packaged_copy_matches():
    p = demo_job_path()
    assert p == ROOT / "examples" / "jobs" / "demo.toml"
    packaged = ROOT / "planner" / "jobs" / "data" / "demo.toml"
    assert packaged.read_text() == p.read_text()


# ------------------------------------------------------------------------------------------------ end to end
TINY = """name = "{name}"
[mandrel]
kind = "yshape"
radius = 50
placement = [0, 0, 15, 0, 0, 30]
[[plies]]
angle = 0
branches = ["A", "B"]
first_course = {first}
courses = 1
step = 5
[decomposition]
method = "rule"
[timing]
layup_speed = 80
[outputs]
report = {report}
figures = {report}
"""


def test_plan_a_real_job_end_to_end(tmp_path):
    from planner.mandrels import YShape
    from planner.outputs import MANAGED

    job = tmp_path / "tiny.toml"
    job.write_text(TINY.format(name="tiny", first=1, report="true"))
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")          # a user's file in the output folder is left alone
    (out / "plans").mkdir()
    (out / "plans" / "my_notes.txt").write_text("mine too")   # ... even inside a folder coafp writes
    (out / "exports").mkdir()
    (out / "exports" / "ply0_c07.ls").write_text("old")      # a file an earlier run wrote (its summary says so)
    (out / "summary.json").write_text(json.dumps({"files": ["exports/ply0_c07.ls"]}))
    r = invoke("plan", job, "-o", out, "--json")
    assert r.exit_code == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["ok"] and summary["n_plans"] == 1
    assert (out / "notes.txt").read_text() == "mine" and (out / "plans" / "my_notes.txt").read_text() == "mine too"
    assert not (out / "exports" / "ply0_c07.ls").exists(), "the earlier run's file this run did not write again"
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["report"] == "report.html" and "staging" not in json.dumps(on_disk)
    assert "plans/ply0_c00.npz" in on_disk["files"] and "plans/my_notes.txt" not in on_disk["files"]
    for name in ("report.html", "courses.png", "joints.png", "margins.png", "platform.png", "coverage.png",
                 "summary.json", "job.toml"):
        assert (out / name).exists(), name
    assert {p.name for p in (out / "exports").iterdir()} >= {"ply0_c00.ls", "ply0_c00.plan.json", "cell.urdf",
                                                            "ply0_c00_robot.csv", "mandrel.stl"}
    assert not [p for p in tmp_path.iterdir() if "staging" in p.name]
    plan = Plan.load(out / "plans" / "ply0_c00")
    # the plan's joints put the roller where the plan says, relative to the (placed) mandrel; between the
    # 5 mm waypoints the time law interpolates joints and task separately, hence the tolerance
    from kinematics.transforms import pose_error

    e = pose_error(CELL.roller_in_mandrel(plan.q, plan.pose, plan.phi), plan.T_mandrel_roller)
    assert np.abs(e[:, :3]).max() < 1e-3 and np.abs(e[:, 3:]).max() < 0.05
    # ... on the placed Y-shape's surface, pressing into it
    from kinematics.transforms import T_from_pose, inv_T

    T_pl = T_from_pose([0, 0, 0.015, 0, 0, np.deg2rad(30)])
    p_geom = (inv_T(T_pl) @ plan.T_mandrel_roller)[:, :3, 3]
    y = YShape(radius=0.05)
    assert np.abs(y.distance(p_geom)).max() < 3e-4  # chords between 5 mm waypoints
    np.testing.assert_allclose(np.einsum("ij,ij->i", (inv_T(T_pl) @ plan.T_mandrel_roller)[:, :3, 2],
                                         y.normal(p_geom)), -1.0, atol=1e-3)
    # never faster than the lay-up speed along the course
    assert np.max(np.diff(plan.s) / plan.dt) <= 0.08 * (1 + 1e-6)
    assert plan.meta["course_width_m"] == pytest.approx(8 * 3.175e-3) and plan.meta["method"] == "rule"
    assert set(MANAGED) >= {"plans", "exports", "report.html"}


def test_infeasible_course_fails_the_job_but_keeps_its_plan(tmp_path):
    job = tmp_path / "wrist.toml"
    # the mandrel where it sat on the former platform (home 16.983 mm higher, docs/platform_geometry.md): there
    # the plan's waypoints themselves enter the wrist zone
    job.write_text(TINY.format(name="wrist", first=0, report="false").replace("placement = [0, 0, 15, 0, 0, 30]",
                                                                              "placement = [0, 0, 16.983, 0, 0, 0]"))
    r = invoke("plan", job, "-o", tmp_path / "out", "--json")
    assert r.exit_code == 1
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    c = summary["courses"][0]
    assert c["status"] == "infeasible" and "wrist_zone" in c["message"]
    plan = Plan.load(tmp_path / "out" / "plans" / "ply0_c00")
    assert any(i["kind"] == "wrist_zone" for i in plan.meta["issues"])
    assert not (tmp_path / "out" / "report.html").exists()


def test_geometry_the_planner_cannot_use_is_bad_input(tmp_path):
    job = tmp_path / "short.toml"
    job.write_text('[mandrel]\nkind = "yshape"\nradius = 50\nlength_b = 30\n[[plies]]\nbranches = ["A", "B"]\n')
    r = invoke("plan", job, "-o", tmp_path / "out")
    assert r.exit_code == 2 and "mandrel" in r.stderr and "length_b" in r.stderr
    job.write_text('[mandrel]\nkind = "cylinder"\nradius = 50\nlength = 200\n[[plies]]\nbranches = ["A", "B"]\n')
    r = invoke("plan", job, "-o", tmp_path / "out")
    assert r.exit_code == 2 and "plies[0]" in r.stderr and "only the Y-shape" in r.stderr
    job.write_text('[mandrel]\nkind = "yshape"\n[[plies]]\nfirst_course = 500\n')
    r = invoke("plan", job, "-o", tmp_path / "out")
    assert r.exit_code == 2 and "plies[0].first_course" in r.stderr


def test_demo_command(tmp_path):
    r = invoke("demo", "-o", tmp_path / "demo", "--quiet", "--json")
    assert r.exit_code == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["ok"] and summary["n_plans"] >= 2
    assert (tmp_path / "demo" / "report.html").stat().st_size > 10_000
    assert len(list((tmp_path / "demo" / "plans").glob("*.npz"))) == summary["n_plans"]


def test_simulate_command_reports_the_wrist_stop_without_correction(tmp_path):
    job = tmp_path / "wrist.toml"
    # the mandrel where it sat on the former platform (home 16.983 mm higher, docs/platform_geometry.md): there
    # the plan's waypoints themselves enter the wrist zone
    job.write_text(TINY.format(name="wrist", first=0, report="false").replace("placement = [0, 0, 15, 0, 0, 30]",
                                                                              "placement = [0, 0, 16.983, 0, 0, 0]"))
    assert invoke("plan", job, "-o", tmp_path / "out", "-q").exit_code == 1   # planned, through the wrist zone
    r = invoke("simulate", tmp_path / "out", "--policy", "none", "--json", "-q")
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["policy"] == "none" and len(res["results"]) == 1
    run = res["results"][0]
    assert run["plan"] == "ply0_c00"
    assert run["completed"] is False and run["fault"] == "wrist_singularity"
    assert run["status"] == "stopped" and run["plan_status"] == "infeasible" and "wrist_zone" in run["plan_first_violation"]
    assert run["cycles"] > 0 and {"fallback_cycles", "held_cycles", "bad_input_cycles"} <= set(run)
    assert r.exit_code == 1


def test_batch_command_summary_and_exit_code(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text(TINY.format(name="good", first=1, report="false"))
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.format(name="bad", first=1, report="false").replace("angle = 0", "angle = 400"))
    r = invoke("batch", good, bad, "-o", tmp_path / "out", "--workers", "0", "--json")
    assert r.exit_code == 1
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["counts"] == {"done": 1, "skipped": 0, "infeasible": 0, "failed": 0, "invalid": 1, "interrupted": 0}
    assert {j["job"]: j["status"] for j in s["jobs"]} == {"good": "done", "bad.toml": "invalid"}
    assert "plies[0].angle" in r.stderr + json.dumps(s)
    r = invoke("batch", good, "-o", tmp_path / "out", "--workers", "0")
    assert r.exit_code == 0 and "skipped" in r.stderr


def test_timed_samples_that_leave_the_safe_set_make_the_course_infeasible(monkeypatch):
    import dataclasses

    from planner import pipeline
    from planner.check import PlanCheck, Violation, ViolationKind
    from planner.jobs import parse_job

    real = pipeline.plan_course

    def with_a_bad_sample(task, cell, job, clearance=None):   # the time law's verdict on its samples
        d, plan = real(task, cell, job, clearance)
        bad = Violation(ViolationKind.OUTSIDE_LIMITS, "J5", sample=7, time=0.056, value=120.3)
        return d, dataclasses.replace(plan, check=plan.check.merged(PlanCheck.of([bad])))

    monkeypatch.setattr(pipeline, "plan_course", with_a_bad_sample)
    pj = pipeline.plan_job(parse_job(TINY.format(name="s", first=1, report="false")))
    planned, results = pj.courses, pj.results
    assert planned[0].decomposition.feasible                 # the waypoints themselves were fine
    assert results[0].status == "infeasible" and "outside_limits J5 at sample 7" in results[0].message
    assert planned[0].plan.feasible is False and planned[0].plan.check.first.joint == "J5"


# ------------------------------------------------------------------------------------------------ issue 16
WRIST2 = TINY.format(name="wrist2", first=0, report="true").replace("placement = [0, 0, 15, 0, 0, 30]\n", "") \
    .replace("courses = 1", "courses = 2")


def _status_rows(html_text: str) -> dict[str, tuple[str, str]]:
    """course -> (status, first violation) from the report's status table."""
    table = re.search(r'<table id="status">(.*?)</table>', html_text, re.S).group(1)
    rows = re.findall(r'<tr class="status-(\w+)"><td>([^<]*)</td><td[^>]*>([^<]*)</td><td>([^<]*)</td>', table)
    return {name: (status, first) for status, name, cell_status, first in rows if status == cell_status}


@pytest.mark.slow
def test_one_infeasible_course_plan_batch_inspect_report_agree(tmp_path):
    job = tmp_path / "wrist2.toml"
    job.write_text(WRIST2)
    out = tmp_path / "out"
    r = invoke("plan", job, "-o", out, "--json")
    assert r.exit_code == 1
    s = json.loads(r.stdout.strip().splitlines()[-1])
    status = {c["name"]: c for c in s["courses"]}
    assert status["ply0_c00"]["status"] == "infeasible" and "wrist_zone" in status["ply0_c00"]["message"]
    assert s["status"] == "infeasible" and s["ok"] is False
    # no runnable program for it: no .LS, no command streams; the plan itself and its JSON are kept
    ex = out / "exports"
    assert not (ex / "ply0_c00.ls").exists() and not list(ex.glob("ply0_c00_*.csv"))
    assert set(s["withheld"]["ply0_c00"]) == {"csv", "fanuc-ls"}
    assert "infeasible" in s["withheld"]["ply0_c00"]["fanuc-ls"]
    assert read_json(ex / "ply0_c00.plan.json").feasible is False
    assert Plan.load(out / "plans" / "ply0_c00").check.first.kind.value == "wrist_zone"
    # a course that is ok keeps its programs
    if status["ply0_c01"]["status"] == "ok":
        assert (ex / "ply0_c01.ls").exists() and (ex / "ply0_c01_robot.csv").exists()
    # the report's first table: every course, its status, the first violation
    html_text = (out / "report.html").read_text()
    rows = _status_rows(html_text)
    assert set(rows) == {"ply0_c00", "ply0_c01"}
    assert rows["ply0_c00"][0] == "infeasible" and "wrist_zone" in rows["ply0_c00"][1]
    assert html_text.index('id="status"') < html_text.index("<h2>Plans</h2>")
    # inspect says which course and why, and exits 1
    r = invoke("inspect", out, "--json")
    assert r.exit_code == 1
    insp = {p["plan"]: p for p in json.loads(r.stdout.strip().splitlines()[-1])["plans"]}
    assert insp["ply0_c00"]["status"] == "infeasible" and "wrist_zone" in insp["ply0_c00"]["first_violation"]
    assert insp["ply0_c01"]["status"] == status["ply0_c01"]["status"]
    r = invoke("inspect", out)
    assert "ply0_c00 infeasible" in r.stderr + r.stdout and "wrist_zone" in r.stderr + r.stdout
    # export refuses the runnable formats of the infeasible plan unless asked, then marks them
    r = invoke("export", out / "plans" / "ply0_c00.npz", "-f", "fanuc-ls", "-f", "csv", "-o", tmp_path / "ex")
    assert r.exit_code == 1 and "infeasible" in r.stderr and not (tmp_path / "ex" / "ply0_c00.ls").exists()
    r = invoke("export", out / "plans" / "ply0_c00.npz", "-f", "fanuc-ls", "-f", "csv", "-o", tmp_path / "ex",
               "--export-infeasible")
    assert r.exit_code == 0, r.stderr
    ls = (tmp_path / "ex" / "ply0_c00.ls").read_text()
    assert "! INFEASIBLE PLAN - DO NOT RUN" in ls.split("/POS")[0]
    assert (tmp_path / "ex" / "ply0_c00_robot.csv").read_text().startswith("# INFEASIBLE PLAN")
    # batch: the same job is infeasible there too (exit 1), now and when skipped on a re-run
    for _ in range(2):
        r = invoke("batch", job, "-o", tmp_path / "batch", "--workers", "0", "--json")
        assert r.exit_code == 1, r.stderr
        b = json.loads(r.stdout.strip().splitlines()[-1])
        assert b["counts"]["infeasible"] == 1 and b["jobs"][0]["status"] == "infeasible"
        assert "ply0_c00" in b["jobs"][0]["message"] and "wrist_zone" in b["jobs"][0]["message"]
    assert not (tmp_path / "batch" / "wrist2" / "exports" / "ply0_c00.ls").exists()


def _no_planning(monkeypatch):
    from planner import pipeline

    def boom(*a, **k):
        raise AssertionError("planning started before the output folder was checked")

    monkeypatch.setattr(pipeline, "plan_job", boom)


@pytest.mark.parametrize("case", ["file", "under_file", "dev_null", "proc"])
def test_unusable_output_folder_exits_2_before_planning(tmp_path, monkeypatch, case):
    job = tmp_path / "j.toml"
    job.write_text(TINY.format(name="j", first=1, report="false"))
    (tmp_path / "a_file").write_text("mine")
    target, named = {"file": (tmp_path / "a_file", tmp_path / "a_file"),
                     "under_file": (tmp_path / "a_file" / "out", tmp_path / "a_file"),
                     "dev_null": (Path("/dev/null"), Path("/dev/null")),
                     "proc": (Path("/proc/coafp-out"), Path("/proc"))}[case]
    _no_planning(monkeypatch)
    r = invoke("plan", job, "-o", target, "--json")
    assert r.exit_code == 2 and str(named) in r.stderr
    assert "Traceback" not in r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["path"] == str(named)
    assert (tmp_path / "a_file").read_text() == "mine"
    r = invoke("batch", job, "-o", target, "--workers", "0")
    assert r.exit_code == 2 and str(named) in r.stderr


def test_read_only_output_folder_exits_2(tmp_path, monkeypatch):
    import os

    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders (the /proc case covers a folder nobody can write)")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    job = tmp_path / "j.toml"
    job.write_text(TINY.format(name="j", first=1, report="false"))
    _no_planning(monkeypatch)
    try:
        r = invoke("plan", job, "-o", ro / "out")
        assert r.exit_code == 2 and str(ro) in r.stderr
    finally:
        ro.chmod(0o700)


def test_version_and_markup_in_tables(tmp_path, monkeypatch):
    r = invoke("--version")
    assert r.exit_code == 0 and re.match(r"coafp \d+\.\d+", r.stdout)
    from planner import pipeline
    from planner.pipeline import CourseResult, JobRun

    run = JobRun("j[red]x[/red]", "h", Path("out"), [CourseResult("c[b]0", 0, 0, "infeasible", message="J5 [deg] [s]")],
                 Path("report.html"))
    monkeypatch.setattr(pipeline, "run_job", lambda *a, **k: run)    # `coafp plan` prints this run's table
    monkeypatch.setenv("COLUMNS", "200")
    job = tmp_path / "j.toml"
    job.write_text(TINY.format(name="j", first=1, report="false"))
    r = invoke("plan", job, "-o", tmp_path / "out")
    assert r.exit_code == 1                                           # the course is infeasible
    text = r.stderr
    assert "duration [s]" in text and "length [mm]" in text and "J5 [deg] [s]" in text and "j[red]x[/red]" in text
    assert "c[b]0" in text


def test_inspect_fits_80_columns(tmp_path):
    plan = synthetic_plan()
    plan.save(tmp_path / "job" / "plans" / "ply0_c00")
    r = subprocess.run([sys.executable, "-m", "planner.cli", "inspect", str(tmp_path / "job")], cwd=ROOT,
                       capture_output=True, text=True, timeout=120, env={**__import__("os").environ, "COLUMNS": "80"})
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip()]
    assert max(len(ln) for ln in lines) <= 80
    row = next(ln for ln in lines if "ply0_c00" in ln)
    assert "ok" in row and "J" in row        # one line per plan: not wrapped


def test_denso_gets_no_fanuc_program(tmp_path):
    from planner.export import export_plan, program_refusal

    denso = Cell.denso_bowl()
    why = program_refusal("fanuc-ls", denso)
    assert "denso_vp6242g" in why and "available for this cell: csv, json, urdf" in why
    assert program_refusal("fanuc-ls", CELL) == "" and program_refusal("csv", denso) == ""
    with pytest.raises(ValueError, match="denso_vp6242g"):
        export_plan(synthetic_plan(), denso, tmp_path, ["json", "fanuc-ls"])
    assert not list(tmp_path.iterdir()), "nothing written"


SOLVE_SPY = r"""
import signal, sys, pathlib
signal.signal(signal.SIGINT, signal.default_int_handler)   # as in a terminal (a background shell ignores it)
import casadi
flag, status = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
real = casadi.nlpsol                                         # the NLP's IPOPT solver is built by casadi.nlpsol

def spy(*a, **k):
    s = real(*a, **k)

    class Solver:
        def __call__(self, **kw):
            flag.write_text("solving")
            try:
                return s(**kw)
            finally:
                status.write_text(s.stats()["return_status"])

        def stats(self):
            return s.stats()

    return Solver()

casadi.nlpsol = spy
from planner.cli import main
sys.exit(main(sys.argv[3:]))
"""


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_interrupt_during_an_nlp_solve_exits_130_and_records_nothing(tmp_path, sig):
    import os
    import signal
    import time

    from planner.decompose.nlp import INTERRUPT_STATUSES

    job = tmp_path / "nlp.toml"
    job.write_text(TINY.format(name="nlp", first=1, report="false").replace('method = "rule"', 'method = "nlp"\n'
                   "grid_step = 0").replace("step = 5", "step = 1"))   # a node at every 1 mm waypoint: a long solve
    flag, status, out = tmp_path / "solving", tmp_path / "status", tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", SOLVE_SPY, str(flag), str(status), "plan", str(job), "-o",
                             str(out), "--json"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not flag.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the NLP never started"
            time.sleep(0.005)
        time.sleep(0.3)                  # inside IPOPT (the solve takes seconds), not in CasADi's set-up
        proc.send_signal(getattr(signal, sig))
        t0 = time.monotonic()
        stdout, stderr = proc.communicate(timeout=30)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert elapsed < 5.0
    assert status.read_text() in INTERRUPT_STATUSES, "the signal landed inside IPOPT"
    assert "interrupted" in stderr and "infeasible" not in stdout + stderr and "no decomposition" not in stderr
    assert json.loads(stdout.strip().splitlines()[-1])["exit_code"] == 130
    assert not (out / "summary.json").exists() and not (out / "plans").exists()
    assert not [p for p in tmp_path.rglob("*") if "stage" in p.name]
    del os


def test_stale_stages_of_killed_runs_are_removed_and_summary_paths_are_final(tmp_path):
    import socket

    from planner.outputs import STAGE_PREFIX, clean_stale_stages, install_outputs

    out = tmp_path / "out"
    out.mkdir()
    host = socket.gethostname()
    dead = out / f"{STAGE_PREFIX}{host}-999999999-abcd1234"      # no such process
    alive = out / f"{STAGE_PREFIX}{host}-1-abcd1234"              # pid 1 runs
    other = out / f"{STAGE_PREFIX}otherhost-999999999-abcd1234"   # another machine's: not ours to judge
    for d in (dead, alive, other):
        (d / "plans").mkdir(parents=True)
    assert clean_stale_stages(out) == [dead]
    assert alive.exists() and other.exists()
    # installing: files move in, the previous run's leftovers go, the user's stay, a folder in the way is named
    stage = tmp_path / "stage"
    (stage / "plans").mkdir(parents=True)
    (stage / "plans" / "a.npz").write_text("new")
    (out / "plans" / "mine.txt").parent.mkdir(exist_ok=True)
    (out / "plans" / "mine.txt").write_text("mine")
    (out / "plans" / "old.npz").write_text("old")
    assert install_outputs(stage, out, ["plans/old.npz", "../outside.txt"]) == ["plans/a.npz"]
    assert (out / "plans" / "a.npz").read_text() == "new" and (out / "plans" / "mine.txt").exists()
    assert not (out / "plans" / "old.npz").exists()
    from planner.outputs import OutputDirError

    (stage / "exports").mkdir()
    (stage / "exports" / "x.csv").write_text("x")
    (out / "exports").write_text("a file of the user's")
    with pytest.raises(OutputDirError, match="exports"):
        install_outputs(stage, out)
    assert (out / "exports").read_text() == "a file of the user's"


def test_simulate_verdict_counts_fallbacks_and_holds():
    import dataclasses
    from types import SimpleNamespace

    from planner.cli import sim_verdict
    from planner.online import Status

    plan = synthetic_plan()
    log = SimpleNamespace(trimmed=lambda name: np.array([Status.OK] * 5 + [Status.FALLBACK] * 3 + [Status.HOLD]))
    done = SimpleNamespace(log=log, metrics=SimpleNamespace(completed=True))
    v = sim_verdict(plan, done)
    assert v["status"] == "degraded" and v["fallback_cycles"] == 3 and v["held_cycles"] == 1 and v["cycles"] == 9
    clean = SimpleNamespace(log=SimpleNamespace(trimmed=lambda name: np.zeros(9, np.int8)), metrics=done.metrics)
    assert sim_verdict(plan, clean)["status"] == "ok"
    assert sim_verdict(dataclasses.replace(plan, check=None), clean)["status"] == "infeasible"
    stopped = SimpleNamespace(log=clean.log, metrics=SimpleNamespace(completed=False))
    assert sim_verdict(plan, stopped)["status"] == "stopped"
