"""Batch mechanics: failures isolated, atomic outputs, skip-if-done by content hash, kill and resume, Dask."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from planner.batch import DONE_MARKER, is_done, run_batch, run_one
from planner.jobs import load_job

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

JOB = """name = "{name}"
[mandrel]
kind = "cylinder"
radius = {radius}
length = 300
[[plies]]
angle = 45
"""


def write_jobs(folder: Path, n: int, broken: int | None = None) -> list[Path]:
    paths = []
    for i in range(n):
        p = folder / f"job{i}.toml"
        text = JOB.format(name=f"job{i}", radius=50 + i)
        if i == broken:
            text = text.replace("angle = 45", "angle = 145")
        p.write_text(text)
        paths.append(p)
    return paths


# the planning functions of these tests (module level: the worker processes import them)
def fake_plan(job, out: Path) -> dict:
    """A stand-in for the pipeline: deterministic output from the job, one failure mode by name."""
    if "boom" in job.name:
        raise RuntimeError(f"planning {job.name} exploded")
    if "crash" in job.name:
        os._exit(3)  # the worker process dies
    (out / "plans").mkdir()
    (out / "plans" / "result.txt").write_text(f"{job.name} {job.spec.mandrel.radius!r} {os.getpid()}")
    return {"n_plans": 1, "radius": job.spec.mandrel.radius}


def slow_plan(job, out: Path) -> dict:
    time.sleep(0.4)
    log = os.environ.get("COAFP_TEST_LOG")
    if log:
        with open(log, "a") as f:
            f.write(job.name + "\n")
    return fake_plan(job, out)


def test_one_broken_job_does_not_stop_the_other_seven(tmp_path):
    jobs = write_jobs(tmp_path, 8, broken=3)
    res = run_batch(jobs, tmp_path / "out", workers=2, plan_fn=fake_plan)
    status = {o.job: o.status for o in res.outcomes}
    assert status.pop("job3.toml") == "invalid"
    assert set(status.values()) == {"done"} and len(status) == 7
    bad = next(o for o in res.outcomes if o.status == "invalid")
    assert "plies[0].angle" in bad.message and "job3.toml" in bad.message
    assert res.exit_code == 1
    for i in (0, 1, 2, 4, 5, 6, 7):
        d = tmp_path / "out" / f"job{i}"
        assert (d / DONE_MARKER).exists() and (d / "plans" / "result.txt").exists()
    assert not (tmp_path / "out" / "job3").exists()
    summary = json.loads((tmp_path / "out" / "batch.json").read_text())
    assert summary["counts"] == {"done": 7, "skipped": 0, "infeasible": 0, "failed": 0, "invalid": 1, "interrupted": 0}
    assert len({(tmp_path / "out" / f"job{i}" / "plans" / "result.txt").read_text().split()[-1]
                for i in (0, 1, 2, 4)}) <= 2, "at most 2 worker processes"


def test_a_raising_job_and_a_dying_worker_are_failures_not_crashes(tmp_path):
    jobs = write_jobs(tmp_path, 4)
    (tmp_path / "job1.toml").write_text(JOB.format(name="boom", radius=60))
    (tmp_path / "job2.toml").write_text(JOB.format(name="crash", radius=70))
    res = run_batch(jobs, tmp_path / "out", workers=2, plan_fn=fake_plan)
    status = {o.job: o.status for o in res.outcomes}
    assert status == {"job0": "done", "boom": "failed", "crash": "failed", "job3": "done"}
    msg = {o.job: o.message for o in res.outcomes}
    assert "exploded" in msg["boom"] and "died" in msg["crash"]
    assert not (tmp_path / "out" / "boom").exists() and not (tmp_path / "out" / "crash").exists()
    assert not any((tmp_path / "out" / ".staging").glob("*")) if (tmp_path / "out" / ".staging").exists() else True


def test_rerun_skips_done_jobs_and_replans_changed_ones(tmp_path):
    jobs = write_jobs(tmp_path, 3)
    out = tmp_path / "out"
    first = run_batch(jobs, out, workers=0, plan_fn=fake_plan)
    assert [o.status for o in first.outcomes] == ["done"] * 3
    again = run_batch(jobs, out, workers=0, plan_fn=fake_plan)
    assert [o.status for o in again.outcomes] == ["skipped"] * 3
    jobs[1].write_text(JOB.format(name="job1", radius=99))  # new content, same name
    third = run_batch(jobs, out, workers=0, plan_fn=fake_plan)
    assert [o.status for o in third.outcomes] == ["skipped", "done", "skipped"]
    assert (out / "job1" / "plans" / "result.txt").read_text().startswith("job1 0.099")
    assert is_done(out / "job1", load_job(jobs[1]).content_hash)


def test_duplicate_names_in_one_batch(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(JOB.format(name="same", radius=50))
    b.write_text(JOB.format(name="same", radius=51))
    res = run_batch([a, b], tmp_path / "out", workers=0, plan_fn=fake_plan)
    assert [o.status for o in res.outcomes] == ["done", "invalid"]
    assert "already used" in res.outcomes[1].message


def test_run_one_leaves_nothing_behind_on_failure(tmp_path):
    (tmp_path / "j.toml").write_text(JOB.format(name="boom", radius=50))
    o = run_one(load_job(tmp_path / "j.toml"), tmp_path / "out", fake_plan)
    assert o.status == "failed"
    assert not (tmp_path / "out" / "boom").exists()
    assert list((tmp_path / "out" / ".staging").iterdir()) == []


def test_killed_batch_resumes_with_only_the_missing_jobs(tmp_path):
    jobs = write_jobs(tmp_path, 8)
    out = tmp_path / "out"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(HERE)!r})
        from test_batch import slow_plan
        from planner.batch import run_batch
        run_batch({[str(j) for j in jobs]!r}, {str(out)!r}, workers=1, plan_fn=slow_plan)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            done = [j for j in range(8) if (out / f"job{j}" / DONE_MARKER).exists()]
            if len(done) >= 3:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the batch did not get going")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    done_before = {f"job{j}" for j in range(8) if (out / f"job{j}" / DONE_MARKER).exists()}
    assert 3 <= len(done_before) < 8
    # no partial job folder: every job folder present is complete
    assert all((out / d.name / DONE_MARKER).exists() for d in out.iterdir() if d.is_dir() and d.name != ".staging")
    log = tmp_path / "log.txt"
    os.environ["COAFP_TEST_LOG"] = str(log)
    try:
        res = run_batch(jobs, out, workers=0, plan_fn=slow_plan)
    finally:
        del os.environ["COAFP_TEST_LOG"]
    planned = set(log.read_text().split())
    assert planned == {f"job{j}" for j in range(8)} - done_before
    assert {o.job for o in res.outcomes if o.status == "skipped"} == done_before
    assert res.ok
    assert not any((out / ".staging").glob("*")) if (out / ".staging").exists() else True


REAL = """name = "{name}"
[mandrel]
kind = "yshape"
radius = {radius}
[[plies]]
angle = 0
branches = ["A", "B"]
first_course = 1
courses = 1
step = 5
[decomposition]
method = "rule"
[outputs]
formats = ["json"]
report = false
figures = false
"""


def real_jobs(tmp_path):
    """Two small real job files (cylinders of 50 and 55 mm) written into ``tmp_path``."""
    jobs = []
    for i, r in enumerate((50, 55)):
        p = tmp_path / f"real{i}.toml"
        p.write_text(REAL.format(name=f"real{i}", radius=r))
        jobs.append(p)
    return jobs


def test_dask_cluster_gives_the_same_plans_as_local_workers(tmp_path):
    pytest.importorskip("distributed")
    import numpy as np
    from distributed import LocalCluster

    from planner.plan import Plan

    jobs = real_jobs(tmp_path)
    local = run_batch(jobs, tmp_path / "local", workers=0)  # local worker processes: see the tests above
    assert local.ok, [o.message for o in local.outcomes]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        dask = run_batch(jobs, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert dask.ok, [o.message for o in dask.outcomes]
    for i in range(2):
        a = Plan.load(tmp_path / "local" / f"real{i}" / "plans" / "ply0_c00")
        b = Plan.load(tmp_path / "dask" / f"real{i}" / "plans" / "ply0_c00")
        assert a.n == b.n > 10
        for k in ("t", "s", "q", "pose", "phi", "theta", "T_mandrel_roller"):
            np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-12)
    # a re-run against the cluster's output skips what is done
    again = run_batch(jobs, tmp_path / "dask", workers=0)
    assert [o.status for o in again.outcomes] == ["skipped", "skipped"]


# ------------------------------------------------------------------------------------------------ interrupts
def sleepy_plan(job, out: Path) -> dict:
    time.sleep(1.0)
    return fake_plan(job, out)


def _wait_for(pred, timeout=60.0, proc=None):
    deadline = time.monotonic() + timeout
    while not pred():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the process ended early: {proc.communicate()}")
        if time.monotonic() > deadline:
            pytest.fail("timed out")
        time.sleep(0.02)


@pytest.mark.slow
def test_ctrl_c_stops_the_batch_command_exit_130_and_the_next_run_resumes(tmp_path):
    jobs = write_jobs(tmp_path, 6)
    out = tmp_path / "out"
    script = textwrap.dedent(f"""
        import signal, sys
        signal.signal(signal.SIGINT, signal.default_int_handler)   # as in a terminal
        sys.path.insert(0, {str(HERE)!r})
        from test_batch import sleepy_plan
        import planner.pipeline

        class Run:                                   # what run_job returns, as far as the batch reads it
            def __init__(self, summary):
                self.summary = summary

            def to_dict(self):
                return self.summary

        planner.pipeline.run_job = lambda job, out_dir, **kw: Run(sleepy_plan(job, out_dir))
        from planner.cli import main
        sys.exit(main(["batch", *{[str(j) for j in jobs]!r}, "-o", {str(out)!r}, "--workers", "0", "--json"]))
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: sum((out / f"job{j}" / DONE_MARKER).exists() for j in range(6)) >= 2, proc=proc)
        os.killpg(proc.pid, signal.SIGINT)                    # Ctrl-C: the whole process group
        t0 = time.monotonic()
        stdout, stderr = proc.communicate(timeout=30)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert elapsed < 5.0
    summary = json.loads((out / "batch.json").read_text())
    status = {j["job"]: j["status"] for j in summary["jobs"]}
    done_before = {k for k, v in status.items() if v == "done"}
    assert len(done_before) >= 2 and set(status.values()) == {"done", "interrupted"}
    assert summary["exit_code"] == 130
    assert summary["counts"]["infeasible"] == 0 and summary["counts"]["failed"] == 0
    assert not any(w in j["message"] for j in summary["jobs"] for w in ("infeasible", "failed", "Traceback"))
    assert json.loads(stdout.strip().splitlines()[-1])["exit_code"] == 130 and "resume" in stderr
    assert not any((out / ".staging").glob("*")) if (out / ".staging").exists() else True
    res = run_batch(jobs, out, workers=0, plan_fn=fake_plan)
    assert {o.job for o in res.outcomes if o.status == "skipped"} == done_before
    assert {o.job for o in res.outcomes if o.status == "done"} == set(status) - done_before
    assert res.ok


@pytest.mark.slow
def test_interrupted_pool_stops_its_workers_within_5_s(tmp_path):
    jobs = write_jobs(tmp_path, 4)
    out = tmp_path / "out"
    script = textwrap.dedent(f"""
        import signal, sys
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sys.path.insert(0, {str(HERE)!r})
        from test_batch import slow_plan
        from planner.batch import BatchInterrupted, run_batch
        try:
            run_batch({[str(j) for j in jobs]!r}, {str(out)!r}, workers=2, plan_fn=slow_plan)
        except BatchInterrupted as exc:
            print("INTERRUPTED", sorted(o.status for o in exc.result.outcomes))
            sys.exit(130)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: (out / ".staging").is_dir() and any((out / ".staging").iterdir()), proc=proc)
        time.sleep(0.1)
        os.kill(proc.pid, signal.SIGINT)                      # the parent only: it must stop its workers
        t0 = time.monotonic()
        stdout, stderr = proc.communicate(timeout=30)
        elapsed = time.monotonic() - t0
        left = subprocess.run(["ps", "-o", "pid=,args=", "-g", str(proc.pid)], capture_output=True, text=True).stdout
        deadline = time.monotonic() + 3.0                     # no worker left in the process group
        while left.strip() and time.monotonic() < deadline:
            time.sleep(0.1)
            left = subprocess.run(["ps", "-o", "pid=,args=", "-g", str(proc.pid)], capture_output=True,
                                  text=True).stdout
        assert not left.strip(), left
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert elapsed < 5.0 and "INTERRUPTED" in stdout and "interrupted" in stdout
    assert "failed" not in stdout


def test_dask_with_a_relative_out_from_another_working_directory(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    from planner.cli import app
    from typer.testing import CliRunner

    jobs = real_jobs(tmp_path)
    here = tmp_path / "elsewhere"
    here.mkdir()
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:         # its worker's working directory: not `here`
        monkeypatch.chdir(here)
        r = CliRunner().invoke(app, ["batch", *map(str, jobs), "-o", "rel/out", "--scheduler",
                                     cluster.scheduler_address, "--json"], catch_exceptions=False)
    assert r.exit_code == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert {j["status"] for j in s["jobs"]} == {"done"}
    for i in range(2):
        d = here / "rel" / "out" / f"real{i}"
        assert (d / DONE_MARKER).is_file() and (d / "plans" / "ply0_c00.npz").is_file()
        assert s["jobs"][i]["out_dir"] == str(d)
    assert not (ROOT / "rel").exists() and not (HERE / "rel").exists()


def test_a_job_folder_with_the_users_files_is_updated_not_replaced(tmp_path):
    jobs = write_jobs(tmp_path, 1)
    out = tmp_path / "out"
    run_batch(jobs, out, workers=0, plan_fn=fake_plan)
    (out / "job0" / "my_notes.txt").write_text("mine")
    (out / "job0" / "plans" / "mine.txt").write_text("mine too")
    jobs[0].write_text(JOB.format(name="job0", radius=77))   # new content: planned again into the same folder
    res = run_batch(jobs, out, workers=0, plan_fn=fake_plan)
    assert res.outcomes[0].status == "done"
    assert (out / "job0" / "my_notes.txt").read_text() == "mine"
    assert (out / "job0" / "plans" / "mine.txt").read_text() == "mine too"
    assert (out / "job0" / "plans" / "result.txt").read_text().startswith("job0 0.077")
    assert is_done(out / "job0", load_job(jobs[0]).content_hash)


def test_an_outcome_whose_folder_this_machine_cannot_see_is_failed(tmp_path):
    from planner.batch import JobOutcome, seen_here

    ghost = JobOutcome("j", "j.toml", "done", "h", str(tmp_path / "nowhere" / "j"))
    o = seen_here(ghost, tmp_path)
    assert o.status == "failed" and "cannot see" in o.message and "shared" in o.message
    (tmp_path / "j").mkdir()
    (tmp_path / "j" / DONE_MARKER).write_text("{}")
    seen = JobOutcome("j", "j.toml", "done", "h", str(tmp_path / "j"))
    assert seen_here(seen, tmp_path) is seen


def test_stages_left_by_a_killed_run_are_removed(tmp_path):
    import socket

    jobs = write_jobs(tmp_path, 1)
    out = tmp_path / "out"
    host = socket.gethostname()
    dead = out / ".staging" / f"oldjob-0123456789ab-{host}-999999999-abcd1234"   # another job, process gone
    alive = out / ".staging" / f"oldjob-0123456789ab-{host}-1-abcd1234"          # pid 1 still runs
    for d in (dead, alive):
        (d / "plans").mkdir(parents=True)
    run_batch(jobs, out, workers=0, plan_fn=fake_plan)
    assert not dead.exists() and alive.exists()
