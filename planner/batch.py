"""Batch planning: many job files, local worker processes or a Dask distributed cluster.

Guarantees:
- one failing job (an exception, an invalid file, even a worker process that dies) does not stop the others;
- staging folders a killed run left (this host's, whose process is gone) are removed by the next run;
- each job's outputs appear atomically: the job is planned into a staging folder ``<out>/.staging/...``
  which is renamed to ``<out>/<job name>/`` only when complete (with ``job.json``, the "done" marker,
  written last);
- a job folder that exists already (an earlier run, the user's own files in it) is updated, not replaced:
  :func:`planner.outputs.install_outputs` moves the new files in and removes only the files the earlier
  run listed (``job.json``'s ``files``);
- re-running skips a job whose ``<out>/<job name>/job.json`` records the same content hash
  (:attr:`planner.jobs.Job.content_hash`: the validated job, the files it refers to, the pipeline version);
  a job planned infeasible stays ``infeasible`` when skipped;
- an interrupt (SIGINT, or SIGTERM through the CLI) stops the batch: nothing more is submitted, the worker
  processes are stopped, the unfinished jobs are ``interrupted`` (never ``failed``) in ``batch.json``, and
  :class:`BatchInterrupted` is raised carrying the partial result; the next run resumes with them;
- ``<out>/batch.json`` summarises the last run.

The output folder is made absolute before any job is sent anywhere. With ``scheduler`` (a Dask scheduler
address) the jobs run as Dask tasks and the workers write the outputs themselves, so they must see
``out_dir`` (same machine or a shared file system): a job a worker reports done whose folder this process
cannot see is ``failed`` with a message saying so.

This module imports light (no numpy): worker processes set their thread limits before numpy is loaded.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import time
import traceback
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from .jobs import Job

__all__ = [
    "DONE_MARKER",
    "EXIT_INTERRUPTED",
    "STATUSES",
    "BatchInterrupted",
    "BatchResult",
    "JobOutcome",
    "JobStatus",
    "is_done",
    "run_batch",
    "run_one",
    "seen_here",
]

DONE_MARKER = "job.json"


class JobStatus(StrEnum):
    """What happened to one job of a batch (:attr:`JobOutcome.status`); a ``str``, so ``batch.json`` and the
    CLI show the values."""

    DONE = "done"
    """planned now, every course ok"""
    SKIPPED = "skipped"
    """already done with the same content"""
    INFEASIBLE = "infeasible"
    """planned (now or before, same content) but some course is infeasible or failed"""
    FAILED = "failed"
    """planning raised or the worker died"""
    INVALID = "invalid"
    """the job file is malformed"""
    INTERRUPTED = "interrupted"
    """stopped by SIGINT/SIGTERM; the next run plans it"""

    def __repr__(self) -> str:     # printed in lists and dicts as the string it was before it was typed
        return repr(self.value)


STATUSES = tuple(JobStatus)
EXIT_INTERRUPTED = 130
PlanFn = Callable[["Job", Path], dict]
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                "VECLIB_MAXIMUM_THREADS")


@dataclass(frozen=True)
class JobOutcome:
    """What happened to one job of a batch.

    Attributes:
        job: the job's name (its output folder under the batch's ``out_dir``), or the file name when invalid.
        source: the job file.
        status: ``done`` (planned now, every course ok), ``skipped`` (already done with the same content),
            ``infeasible`` (planned, now or before with the same content, but some course is infeasible or
            failed: see ``summary``), ``failed`` (planning raised or the worker died), ``invalid`` (the job
            file is malformed), ``interrupted`` (stopped by SIGINT/SIGTERM; the next run plans it).
        content_hash: the job's content hash (``None`` when invalid).
        out_dir: the job's output folder (``None`` unless done/skipped).
        message: the error for failed/invalid jobs, else a short note.
        seconds: wall time of the planning [s].
        summary: what the planning function returned (plans, durations, issues ...).
    """

    job: str
    source: str
    status: JobStatus
    content_hash: str | None = None
    out_dir: str | None = None
    message: str = ""
    seconds: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", JobStatus(self.status))   # ValueError naming a status that is none


@dataclass(frozen=True)
class BatchResult:
    """All outcomes of a batch, in the order the jobs were given."""

    outcomes: list[JobOutcome]
    out_dir: Path
    seconds: float

    def count(self, status: JobStatus) -> int:
        """How many jobs ended with ``status``."""
        return sum(o.status == status for o in self.outcomes)

    @property
    def ok(self) -> bool:
        """True when every job is done or skipped."""
        return all(o.status in (JobStatus.DONE, JobStatus.SKIPPED) for o in self.outcomes)

    @property
    def interrupted(self) -> bool:
        """True when the batch was stopped by an interrupt."""
        return any(o.status == JobStatus.INTERRUPTED for o in self.outcomes)

    @property
    def exit_code(self) -> int:
        """0 when every job is done or skipped, 130 when interrupted, else 1 (a job infeasible, failed or
        invalid)."""
        return 0 if self.ok else EXIT_INTERRUPTED if self.interrupted else 1

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"out_dir": str(self.out_dir), "seconds": self.seconds, "exit_code": self.exit_code,
                "counts": {s.value: self.count(s) for s in STATUSES},
                "jobs": [asdict(o) for o in self.outcomes]}


class BatchInterrupted(KeyboardInterrupt):
    """The batch was interrupted; ``result`` holds what finished (the rest ``interrupted``), already
    written to ``batch.json``."""

    def __init__(self, result: BatchResult):
        super().__init__("batch interrupted")
        self.result = result


# --------------------------------------------------------------------------------------------- one job
def _marker(final_dir: Path) -> dict[str, Any]:
    try:
        d = json.loads((Path(final_dir) / DONE_MARKER).read_text())
    except (OSError, ValueError):
        return {}
    return d if isinstance(d, dict) else {}


def is_done(final_dir: Path, content_hash: str) -> bool:
    """True when ``final_dir`` holds a completed job (done or infeasible) with this content hash."""
    d = _marker(final_dir)
    return d.get("status") in (JobStatus.DONE, JobStatus.INFEASIBLE) and d.get("content_hash") == content_hash


def _skipped(job: Job, final: Path) -> JobOutcome:
    """The outcome of a job already planned with the same content: ``skipped``, or ``infeasible`` again."""
    d = _marker(final)
    src = str(job.source) if job.source else ""
    s = d.get("summary")
    summary: dict[str, Any] = s if isinstance(s, dict) else {}
    if d.get("status") == JobStatus.INFEASIBLE:
        return JobOutcome(job.name, src, JobStatus.INFEASIBLE, job.content_hash, str(final),
                          "already planned with the same content: " + _infeasible_note(summary), 0.0, summary)
    return JobOutcome(
        job.name,
        src,
        JobStatus.SKIPPED,
        job.content_hash,
        str(final),
        "already done (same content hash)",
        0.0,
        summary,
    )


def _infeasible_note(summary: dict[str, Any]) -> str:
    bad = [c for c in summary.get("courses", []) if isinstance(c, dict) and c.get("status") != "ok"]
    if not bad:
        return "some course is not ok"
    c = bad[0]
    more = f" (+{len(bad) - 1} more)" if len(bad) > 1 else ""
    return f"{c.get('name')} {c.get('status')}: {c.get('message', '')}{more}"


def _default_plan_fn(job: Job, out_dir: Path) -> dict:
    from .pipeline import run_job

    return run_job(job, out_dir, quiet=True).to_dict()


def run_one(job: Job, out_root: str | Path, plan_fn: PlanFn | None = None) -> JobOutcome:
    """Plan one job into ``<out_root>/<job.name>/`` atomically (skip when already done); never raises for a
    planning error (the outcome says ``failed``)."""
    out_root = Path(os.path.abspath(out_root))
    final = out_root / job.name
    src = str(job.source) if job.source else ""
    if is_done(final, job.content_hash):
        return _skipped(job, final)
    staging = out_root / ".staging"
    staging.mkdir(parents=True, exist_ok=True)
    _clean_stage(out_root, job)  # left by a killed run of this job
    stage = (
        staging
        / f"{job.name}-{job.content_hash[:12]}-{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    )
    stage.mkdir()
    t0 = time.perf_counter()
    try:
        summary = (plan_fn or _default_plan_fn)(job, stage)
    except BaseException as exc:
        shutil.rmtree(stage, ignore_errors=True)
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        tb = traceback.format_exception_only(type(exc), exc)
        return JobOutcome(
            job.name,
            src,
            JobStatus.FAILED,
            job.content_hash,
            None,
            "".join(tb).strip(),
            time.perf_counter() - t0,
        )
    seconds = time.perf_counter() - t0
    if isinstance(summary, dict) and "out_dir" in summary:
        summary = {**summary, "out_dir": str(final)}  # where the outputs are, not the stage they were made in
    status = (
        JobStatus.INFEASIBLE if isinstance(summary, dict) and summary.get("ok") is False else JobStatus.DONE
    )
    try:
        files = _commit(stage, final, staging, job, status, seconds, summary)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    msg = _infeasible_note(summary) if status == JobStatus.INFEASIBLE else ""
    return JobOutcome(
        job.name,
        src,
        status,
        job.content_hash,
        str(final),
        msg,
        seconds,
        {**summary, "files": files} if isinstance(summary, dict) else summary,
    )


def _clean_stale_stages(out_root: Path) -> None:
    """Remove the staging folders of any job that a killed run on this host left (its process is gone)."""
    from .outputs import pid_alive

    host = socket.gethostname()
    for d in (out_root / ".staging").glob("*"):
        rest, pid, _ = (d.name.rsplit("-", 2) + ["", ""])[:3]
        if (
            rest.endswith(f"-{host}")
            and pid.isdigit()
            and int(pid) != os.getpid()
            and not pid_alive(int(pid))
        ):
            shutil.rmtree(d, ignore_errors=True)


def _clean_stage(out_root: Path, job: Job) -> None:
    """Remove the staging folders of ``job`` (left by a killed run or a dead worker)."""
    for stale in (out_root / ".staging").glob(f"{job.name}-{job.content_hash[:12]}-*"):
        shutil.rmtree(stale, ignore_errors=True)


def _commit(
    stage: Path, final: Path, staging: Path, job: Job, status: str, seconds: float, summary: Any
) -> list[str]:
    """Put the completed ``stage`` at ``final`` with its ``job.json`` marker (written last); returns the
    job's files.

    A new ``final`` is the stage renamed (atomic). An existing one (an earlier run, the user's files) is
    updated: its marker goes first (so a run killed half-way is not taken as done), then
    :func:`planner.outputs.install_outputs` moves the new files in and removes only the files the earlier
    marker listed; the user's files stay.
    """
    from .outputs import files_under, install_outputs

    files = sorted(set(files_under(stage)) | {DONE_MARKER})
    marker = {
        "status": status,
        "job": job.name,
        "source": str(job.source or ""),
        "content_hash": job.content_hash,
        "seconds": seconds,
        "summary": summary,
        "files": files,
    }
    text = json.dumps(marker, indent=2, default=str)
    if not final.exists():
        (stage / DONE_MARKER).write_text(text)
        os.replace(stage, final)
        return files
    old = _marker(final).get("files") or []
    (final / DONE_MARKER).unlink(missing_ok=True)
    install_outputs(stage, final, [f for f in old if isinstance(f, str) and f != DONE_MARKER])
    tmp = final / f".{DONE_MARKER}.{uuid.uuid4().hex[:8]}"
    tmp.write_text(text)
    os.replace(tmp, final / DONE_MARKER)
    shutil.rmtree(stage, ignore_errors=True)
    return files


def _init_worker() -> None:
    for k in _THREAD_VARS:
        os.environ[k] = "1"


def _worker_entry(job: Job, out_root: str, plan_fn: PlanFn | None) -> JobOutcome:
    _init_worker()
    return run_one(job, out_root, plan_fn)


# --------------------------------------------------------------------------------------------- the batch
def _load_all(paths: Sequence[str | Path]) -> tuple[list[Job | None], list[JobOutcome | None]]:
    from .jobs import JobFileError, load_job

    jobs: list[Job | None] = []
    pre: list[JobOutcome | None] = []
    names: dict[str, str] = {}
    for p in paths:
        try:
            job = load_job(p)
        except JobFileError as exc:
            jobs.append(None)
            pre.append(JobOutcome(Path(p).name, str(p), JobStatus.INVALID, message=str(exc)))
            continue
        other = names.get(job.name)
        if other is not None and other != job.content_hash:
            jobs.append(None)
            pre.append(
                JobOutcome(
                    job.name,
                    str(p),
                    JobStatus.INVALID,
                    job.content_hash,
                    message=f"{p}: name '{job.name}' is already used by another job of this batch",
                )
            )
            continue
        names[job.name] = job.content_hash
        jobs.append(job)
        pre.append(None)
    return jobs, pre


def run_batch(
    job_paths: Sequence[str | Path],
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    plan_fn: PlanFn | None = None,
    on_outcome: Callable[[JobOutcome], None] | None = None,
) -> BatchResult:
    """Plan every job of ``job_paths`` into ``out_dir/<job name>/``.

    ``workers``: local worker processes (default: min(#jobs, #cores)); 0 runs in this process.
    ``scheduler``: a Dask scheduler address (``tcp://host:port``) — the jobs then run on that cluster.
    ``plan_fn(job, stage_dir) -> summary dict`` plans one job (default: :func:`planner.pipeline.run_job`);
    it must be importable by the workers (a module-level function). ``on_outcome`` is called as each
    job ends (progress). Returns the outcomes in the given order; also writes ``out_dir/batch.json``.
    """
    t0 = time.perf_counter()
    from .outputs import check_output_dir

    out = check_output_dir(out_dir)  # absolute: the same folder for every worker, local or remote
    out.mkdir(parents=True, exist_ok=True)
    _clean_stale_stages(out)
    jobs, outcomes = _load_all(job_paths)
    for o in outcomes:
        if o is not None and on_outcome:
            on_outcome(o)
    todo: list[int] = []
    queued: dict[int, Job] = {}  # the jobs of ``todo``
    for i, job in enumerate(jobs):
        if job is None:
            continue
        if is_done(out / job.name, job.content_hash):
            o = outcomes[i] = _skipped(job, out / job.name)
            if on_outcome:
                on_outcome(o)
        elif any(q.name == job.name for q in queued.values()):
            o = outcomes[i] = JobOutcome(
                job.name,
                str(job.source or ""),
                JobStatus.SKIPPED,
                job.content_hash,
                str(out / job.name),
                "duplicate of an earlier job in this batch",
            )
            if on_outcome:
                on_outcome(o)
        else:
            todo.append(i)
            queued[i] = job

    def finish(i: int, o: JobOutcome) -> None:
        outcomes[i] = o
        if on_outcome:
            on_outcome(o)

    interrupted = False
    try:
        if todo:
            if scheduler:
                _run_dask(scheduler, list(queued.items()), out, plan_fn, finish)
            elif workers == 0:
                for i in todo:
                    finish(i, run_one(queued[i], out, plan_fn))
            else:
                n = max(1, min(workers or (os.cpu_count() or 1), len(todo)))
                _run_local(n, list(queued.items()), out, plan_fn, finish)
    except KeyboardInterrupt:
        interrupted = True
        for i in todo:
            if outcomes[i] is None:
                job = jobs[i]
                assert job is not None
                _clean_stage(out, job)
                outcomes[i] = JobOutcome(
                    job.name,
                    str(job.source or ""),
                    JobStatus.INTERRUPTED,
                    job.content_hash,
                    message="interrupted before it finished; the next run plans it",
                )
    result = BatchResult([o for o in outcomes if o is not None], out, time.perf_counter() - t0)
    tmp = out / f".batch.json.{uuid.uuid4().hex[:8]}"
    tmp.write_text(json.dumps(result.to_dict(), indent=2, default=str))
    os.replace(tmp, out / "batch.json")
    staging = out / ".staging"
    if staging.is_dir() and not any(staging.iterdir()):
        staging.rmdir()
    if interrupted:
        raise BatchInterrupted(result)
    return result


def _run_local(
    n: int,
    items: list[tuple[int, Job]],
    out: Path,
    plan_fn: PlanFn | None,
    finish: Callable[[int, JobOutcome], None],
) -> None:
    """Local worker processes (spawned: safe with threads; thread pools limited to 1 per worker).

    If a worker process dies (killed, segfault, out of memory) the pool breaks and every job not yet
    finished is retried alone in a fresh one-worker pool; a job whose worker dies there has failed.
    """
    broken = _pool_round(n, items, out, plan_fn, finish)
    for i, job in broken:
        again = _pool_round(1, [(i, job)], out, plan_fn, finish)
        if again:
            _clean_stage(out, job)
            finish(
                i,
                JobOutcome(
                    job.name,
                    str(job.source or ""),
                    JobStatus.FAILED,
                    job.content_hash,
                    message="the worker process died while planning this job",
                ),
            )


def _pool_round(
    n: int,
    items: list[tuple[int, Job]],
    out: Path,
    plan_fn: PlanFn | None,
    finish: Callable[[int, JobOutcome], None],
) -> list[tuple[int, Job]]:
    """Run ``items`` on a pool of ``n`` processes; returns the jobs lost to a broken pool."""
    import multiprocessing as mp

    lost: list[tuple[int, Job]] = []
    pool = ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"), initializer=_init_worker)
    try:
        futs: dict[Future, tuple[int, Job]] = {
            pool.submit(_worker_entry, job, str(out), plan_fn): (i, job) for i, job in items
        }
        remaining = set(futs)
        while remaining:
            done, remaining = wait(remaining, return_when=FIRST_COMPLETED)
            for f in done:
                i, job = futs[f]
                try:
                    finish(i, f.result())
                except BrokenProcessPool:
                    lost.append((i, job))
                except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable result
                    finish(
                        i,
                        JobOutcome(
                            job.name,
                            str(job.source or ""),
                            JobStatus.FAILED,
                            job.content_hash,
                            message=f"{type(exc).__name__}: {exc}",
                        ),
                    )
    except KeyboardInterrupt:
        _stop_pool(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return sorted(lost, key=lambda x: x[0])


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop an interrupted pool now: nothing more is started, its worker processes are terminated (SIGTERM,
    then SIGKILL after 2 s) — they may be inside a solver that would otherwise run on."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + 2.0
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(1.0)


def _run_dask(
    address: str,
    items: list[tuple[int, Job]],
    out: Path,
    plan_fn: PlanFn | None,
    finish: Callable[[int, JobOutcome], None],
) -> None:
    """The jobs as tasks on the Dask cluster at ``address``."""
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - dask is an optional extra
        raise RuntimeError("--scheduler needs dask.distributed (pip install 'coafp[dask]')") from exc
    out = Path(os.path.abspath(out))  # the workers get this path, whatever their working directory
    with Client(address, timeout=30) as client:
        futs = {
            client.submit(
                _worker_entry,
                job,
                str(out),
                plan_fn,
                key=f"coafp-{job.name}-{job.content_hash[:12]}",
                pure=False,
                retries=1,
            ): (i, job)
            for i, job in items
        }
        try:
            for f in as_completed(futs):
                i, job = futs[f]
                try:
                    o = f.result()
                except Exception as exc:  # noqa: BLE001 - a lost worker, a cancelled task...
                    o = JobOutcome(
                        job.name,
                        str(job.source or ""),
                        JobStatus.FAILED,
                        job.content_hash,
                        message=f"{type(exc).__name__}: {exc}",
                    )
                finish(i, seen_here(o, out))
        except KeyboardInterrupt:
            client.cancel(list(futs), force=True)
            raise


def seen_here(o: JobOutcome, out: Path) -> JobOutcome:
    """A worker's outcome ``o`` as this process sees it under ``out``: ``failed`` when the folder it reports
    is not visible from here (the worker's file system is not this one: ``out_dir`` must be on a folder
    every worker shares); ``o`` itself otherwise."""
    if (
        o.status in (JobStatus.DONE, JobStatus.INFEASIBLE)
        and o.out_dir
        and not (Path(o.out_dir) / DONE_MARKER).is_file()
    ):
        return JobOutcome(
            o.job,
            o.source,
            JobStatus.FAILED,
            o.content_hash,
            None,
            f"the worker wrote {o.out_dir}, which this machine cannot see: give -o a folder every "
            f"Dask worker shares with this machine (a shared file system)",
            o.seconds,
            o.summary,
        )
    return o
